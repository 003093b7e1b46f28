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
