"""Alembic, configured from code: the scripts live in the top-level `migrations` package.

`upgrade(url)` brings a database to the head revision (the app calls it at start-up through
`open_store`); `status(url)` reports current vs head revision and SQLite's integrity check.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util.exc import CommandError
from sqlalchemy import Connection, Engine, text
from sqlalchemy.exc import DBAPIError

from fesapp.store.db import (
    StoreError,
    make_engine,
    make_readonly_engine,
    one_line,
    parse_url,
    resolve_url,
    sqlite_path,
)


def migrations_dir() -> Path:
    import migrations

    return Path(migrations.__file__).resolve().parent


def alembic_config(connection: Connection | None = None) -> Config:
    """An Alembic Config without an ini file; `connection` is what env.py migrates."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    heads = ScriptDirectory.from_config(alembic_config()).get_heads()
    if len(heads) != 1:
        raise RuntimeError(f"migrations must have exactly one head, found {heads}")
    return heads[0]


def current_revision(connection: Connection) -> str | None:
    return MigrationContext.configure(connection).get_current_revision()


# Any constant: PostgreSQL advisory lock that keeps two app instances from migrating at once.
_PG_MIGRATION_LOCK = 0x46455341  # "FESA"


def _lock(connection: Connection) -> None:
    """Serialize migrations. SQLite: the transaction began with BEGIN IMMEDIATE (see db)."""
    if connection.dialect.name == "postgresql":
        connection.execute(text(f"SELECT pg_advisory_xact_lock({_PG_MIGRATION_LOCK})"))


@contextmanager
def _migration(engine: Engine) -> Iterator[Connection]:
    """One transaction for a migration: all of it is applied, or none (also on SQLite).

    SQLite: batch mode recreates a table (copy, drop, rename), and dropping a table that other
    rows refer to fails while foreign keys are enforced. SQLite's own procedure for such schema
    changes is followed: foreign keys off for the migration (the pragma is a no-op inside a
    transaction, so it is set before BEGIN), `PRAGMA foreign_key_check` before the commit (any
    violation rolls everything back), foreign keys on again afterwards."""
    with engine.connect() as connection:
        raw = connection.connection.driver_connection if _is_sqlite(connection) else None
        if raw is not None:
            raw.execute("PRAGMA foreign_keys=OFF")
        try:
            with connection.begin():
                _lock(connection)
                yield connection
                if raw is not None:
                    broken = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                    if broken:
                        raise StoreError(
                            f"the migration would break {len(broken)} reference(s) between "
                            f"tables (first: {tuple(broken[0])}); nothing was changed"
                        )
        finally:
            if raw is not None:
                raw.execute("PRAGMA foreign_keys=ON")


def _is_sqlite(connection: Connection) -> bool:
    return connection.dialect.name == "sqlite"


def upgrade_engine(engine: Engine, revision: str = "head") -> None:
    """Upgrade in one transaction: all of it is applied, or none (also on SQLite)."""
    with _migration(engine) as connection:
        command.upgrade(alembic_config(connection), revision)


def downgrade_engine(engine: Engine, revision: str) -> None:
    with _migration(engine) as connection:
        command.downgrade(alembic_config(connection), revision)


def upgrade(url: str | None = None, revision: str = "head") -> None:
    """Migrate the database at `url` (see `resolve_url`) to `revision`; a foreign database is
    refused untouched (see `fesapp.store.identify`)."""
    from fesapp.store.identify import check_database

    check_database(url, create=True)
    engine = make_engine(url)
    try:
        upgrade_engine_checked(engine, revision)
    finally:
        engine.dispose()


def upgrade_engine_checked(engine: Engine, revision: str = "head") -> None:
    """`upgrade_engine`, with database errors (unreachable, damaged, locked) as StoreError."""
    where = engine.url.render_as_string(hide_password=True)
    try:
        upgrade_engine(engine, revision)
    except DBAPIError as exc:
        raise StoreError(f"cannot migrate the database {where}: {one_line(exc.orig)}") from exc
    except CommandError as exc:  # e.g. a revision this version of fesapp does not know
        raise StoreError(
            f"cannot migrate the database {where}: {exc}. Was it written by a newer fesapp?"
        ) from exc


@dataclass(frozen=True)
class DatabaseStatus:
    url: str  # with any password hidden
    current: str | None
    head: str
    integrity: str  # "ok", SQLite's messages, or "not applicable" for PostgreSQL
    file_mode: int | None  # permission bits of the SQLite file

    @property
    def ok(self) -> bool:
        private = self.file_mode is None or self.file_mode & 0o077 == 0
        return self.current == self.head and self.integrity in ("ok", "not applicable") and private


def status(url: str | None = None) -> DatabaseStatus:
    """Revision and integrity of the database at `url`, without changing it: the database is
    identified first (a foreign one is refused) and then read through a read-only engine."""
    from fesapp.store.identify import check_database

    check_database(url, create=False)
    path = sqlite_path(parse_url(resolve_url(url)))
    if path is not None and path.stat().st_size == 0:  # an empty file: no schema to read
        return DatabaseStatus(
            url=parse_url(resolve_url(url)).render_as_string(hide_password=True),
            current=None,
            head=head_revision(),
            integrity="ok",
            file_mode=path.stat().st_mode & 0o777,
        )
    engine = make_readonly_engine(url)
    try:
        try:
            with engine.connect() as connection:
                current = current_revision(connection)
                if engine.dialect.name == "sqlite":
                    rows = connection.execute(text("PRAGMA integrity_check")).scalars().all()
                    integrity = "; ".join(str(r) for r in rows)
                else:
                    integrity = "not applicable"
        except DBAPIError as exc:
            where = engine.url.render_as_string(hide_password=True)
            raise StoreError(f"cannot read the database {where}: {one_line(exc.orig)}") from exc
        mode = path.stat().st_mode & 0o777 if path is not None else None
        return DatabaseStatus(
            url=parse_url(resolve_url(url)).render_as_string(hide_password=True),
            current=current,
            head=head_revision(),
            integrity=integrity,
            file_mode=mode,
        )
    finally:
        engine.dispose()
