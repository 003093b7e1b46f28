"""Migrations: one head, empty -> head, models == migrated schema, down to base and up again."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect

from fesapp.store.db import make_engine
from fesapp.store.migrate import (
    alembic_config,
    current_revision,
    downgrade_engine,
    head_revision,
    upgrade_engine,
)
from fesapp.store.models import Base

TABLES = set(Base.metadata.tables)


def test_single_head() -> None:
    heads = ScriptDirectory.from_config(alembic_config()).get_heads()
    assert len(heads) == 1, heads
    assert head_revision() == heads[0]


def _differences(engine) -> list:
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        return compare_metadata(context, Base.metadata)


def test_upgrade_from_empty_matches_models(db_url: str) -> None:
    engine = make_engine(db_url)
    try:
        assert TABLES.isdisjoint(inspect(engine).get_table_names())
        upgrade_engine(engine)
        with engine.connect() as conn:
            assert current_revision(conn) == head_revision()
        assert set(inspect(engine).get_table_names()) >= TABLES
        assert _differences(engine) == []
    finally:
        engine.dispose()


def test_downgrade_to_base_and_up_again(db_url: str) -> None:
    engine = make_engine(db_url)
    try:
        upgrade_engine(engine)
        downgrade_engine(engine, "base")
        assert TABLES.isdisjoint(inspect(engine).get_table_names())
        with engine.connect() as conn:
            assert current_revision(conn) is None
        upgrade_engine(engine)
        assert _differences(engine) == []
    finally:
        engine.dispose()


def test_migration_detects_a_model_change(db_url: str) -> None:
    """The comparison above can fail: a column the migrations lack is reported."""
    from sqlalchemy import Column, Integer, MetaData, Table

    engine = make_engine(db_url)
    try:
        upgrade_engine(engine)
        changed = MetaData(naming_convention=Base.metadata.naming_convention)
        for table in Base.metadata.tables.values():
            table.to_metadata(changed)
        Table("patients", changed, Column("extra", Integer), extend_existing=True)
        with engine.connect() as conn:
            context = MigrationContext.configure(conn, opts={"compare_type": True})
            diffs = compare_metadata(context, changed)
        assert any(d[0] == "add_column" and d[3].name == "extra" for d in diffs), diffs
    finally:
        engine.dispose()


def test_database_from_a_newer_version_is_refused_clearly(db_url: str) -> None:
    import pytest
    from sqlalchemy import text

    from fesapp.store import StoreError, open_store

    engine = make_engine(db_url)
    try:
        upgrade_engine(engine)
        with engine.begin() as conn:
            conn.execute(text("UPDATE alembic_version SET version_num = 'f00dcafe'"))
    finally:
        engine.dispose()
    with pytest.raises(StoreError, match=r"f00dcafe.*newer fesapp"):
        open_store(db_url)


def test_0003_down_and_up_keeps_sessions_and_their_owner_columns_come_back(db_url: str) -> None:
    from sqlalchemy import text

    engine = make_engine(db_url)
    try:
        upgrade_engine(engine, "0002")
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO therapists (id, username, password_hash, role, active,"
                    " failed_logins, created_at) VALUES (1, 't', 'h', 'therapist', true, 0,"
                    " '2026-01-01 00:00:00')"
                )
            )
            conn.execute(text("INSERT INTO patients VALUES (1, 'P-001', '2026-01-01 00:00:00')"))
            conn.execute(
                text(
                    "INSERT INTO limits_versions (id, patient_id, version, created_at,"
                    " max_frequency_hz, max_pulse_width_step_us, angle_min_rad, angle_max_rad,"
                    " max_trial_s, max_session_s) VALUES (1, 1, 1, '2026-01-01 00:00:00',"
                    " 40, 80, -0.3, 2.5, 10, 3600)"
                )
            )
            conn.execute(
                text(
                    "INSERT INTO sessions (id, patient_id, therapist_id, limits_id, started_at,"
                    " status, config) VALUES (1, 1, 1, 1, '2026-01-01 00:00:00', 'running', '{}')"
                )
            )
        upgrade_engine(engine, "0003")
        columns = {c["name"] for c in inspect(engine).get_columns("sessions")}
        assert {"owner_host", "owner_pid", "owner_start"} <= columns
        assert "store_meta" in inspect(engine).get_table_names()
        with engine.connect() as conn:
            row = conn.execute(text("SELECT status, owner_pid FROM sessions")).one()
        assert tuple(row) == ("running", None)  # a pre-0003 session: no owner recorded
        downgrade_engine(engine, "0002")
        columns = {c["name"] for c in inspect(engine).get_columns("sessions")}
        assert "owner_pid" not in columns and "store_meta" not in inspect(engine).get_table_names()
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM sessions")).scalar() == 1
        upgrade_engine(engine)
        assert _differences(engine) == []
    finally:
        engine.dispose()


def test_every_migration_down_and_up_keeps_a_stored_session_with_its_trials(
    store, therapist
) -> None:
    """A clinic's database is full of rows that refer to each other: batch mode's table rebuilds
    (SQLite) must not trip over them. Before the fix, 0004's rebuild of `patients` failed with
    "FOREIGN KEY constraint failed" on any database holding a session."""
    from sqlalchemy import text

    from tests.store.factories import make_trial

    with store.unit_of_work(therapist) as repo:
        patient = repo.get_patient_by_code("P-001")
        session = repo.start_session(patient.id, {"task": "reach"})
        repo.add_trial(session.id, make_trial(0, 20))
        repo.add_trial(session.id, make_trial(1, 20, status="aborted"))
    engine = store.engine
    scripts = ScriptDirectory.from_config(alembic_config())
    for revision in [r.revision for r in scripts.walk_revisions()][1:]:  # head ... 0001
        downgrade_engine(engine, revision)
        upgrade_engine(engine)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM trials")).scalar() == 2
        if engine.dialect.name == "sqlite":  # PostgreSQL enforces references at every step
            assert conn.execute(text("PRAGMA foreign_key_check")).fetchall() == []
    assert _differences(engine) == []
