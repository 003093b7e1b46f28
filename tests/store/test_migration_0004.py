"""Migration 0004 (clinical record) down and up with data in the tables it changes."""

from __future__ import annotations

from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text

from fesapp.store.db import make_engine
from fesapp.store.migrate import alembic_config, downgrade_engine, upgrade_engine

NEW_TABLES = {"trial_ratings", "session_records"}


def _before_0004() -> str:
    down = ScriptDirectory.from_config(alembic_config()).get_revision("0004").down_revision
    assert isinstance(down, str)
    return down


def test_0004_down_keeps_patients_and_up_gives_the_default_limit(db_url: str) -> None:
    engine = make_engine(db_url)
    try:
        upgrade_engine(engine)
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO patients (code, created_at, comfort_limit, archived_at) "
                    "VALUES ('P-1', '2026-03-02 09:00:00', 5, '2026-03-03 09:00:00')"
                )
            )
        downgrade_engine(engine, _before_0004())
        names = set(inspect(engine).get_table_names())
        assert NEW_TABLES.isdisjoint(names)
        columns = {c["name"] for c in inspect(engine).get_columns("patients")}
        assert {"comfort_limit", "archived_at"}.isdisjoint(columns)
        upgrade_engine(engine)
        assert set(inspect(engine).get_table_names()) >= NEW_TABLES
        with engine.connect() as conn:
            row = conn.execute(text("SELECT code, comfort_limit, archived_at FROM patients")).one()
        assert tuple(row) == ("P-1", 7, None)  # the record survives; archive was undone
    finally:
        engine.dispose()


def test_0004_refuses_a_comfort_limit_outside_the_scale(db_url: str) -> None:
    import pytest
    from sqlalchemy.exc import IntegrityError

    engine = make_engine(db_url)
    try:
        upgrade_engine(engine)
        with pytest.raises(IntegrityError), engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO patients (code, created_at, comfort_limit) "
                    "VALUES ('P-2', '2026-03-02 09:00:00', 11)"
                )
            )
    finally:
        engine.dispose()
