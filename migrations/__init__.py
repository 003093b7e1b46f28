"""Alembic migrations of the clinical store; run through `fesapp.store.migrate` (no alembic.ini)."""
