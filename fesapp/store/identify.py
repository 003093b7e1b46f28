"""Is this database ours? Decided by reading only, before anything may write to it.

Opening a SQLite file through `make_engine` switches it to WAL and migrating creates tables, so
a file that is not a fesapp database must be recognised first and refused untouched:

- "missing": no file (or, on PostgreSQL, no tables at all): fesapp may create its schema;
- "empty": a SQLite file of 0 bytes, or a database with no tables (an `alembic_version` table
  without a row counts as none: that is a fesapp database downgraded to base);
- "fesapp": `alembic_version` holds a revision and fesapp's core tables exist;
- anything else is foreign, and `check_ours` raises StoreError without writing a byte.

SQLite files are read through a read-only `file:` URI (`mode=ro`) so that even the check cannot
change the header or create -wal/-shm files.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from sqlalchemy import create_engine, inspect, text
from sqlalchemy.engine import URL
from sqlalchemy.exc import DBAPIError

from fesapp.store.db import StoreError, one_line, readonly_uri

SQLITE_MAGIC = b"SQLite format 3\x00"
# Tables of the first migration: a database with a revision but without these is not ours.
CORE_TABLES = frozenset({"therapists", "patients", "sessions", "trials", "audit_log"})
VERSION_TABLE = "alembic_version"


def _classify(tables: set[str], revisions: list[str], where: str) -> str:
    if not tables or (tables == {VERSION_TABLE} and not revisions):
        return "empty"
    if VERSION_TABLE in tables and revisions and tables >= CORE_TABLES:
        return "fesapp"
    raise StoreError(
        f"{where} is not a fesapp database (it has other tables: "
        f"{', '.join(sorted(tables)[:5])}{', ...' if len(tables) > 5 else ''}); "
        "nothing was changed"
    )


def identify_sqlite(path: Path) -> str:
    """'missing', 'empty' or 'fesapp' for the SQLite file `path`; StoreError if foreign."""
    try:
        if not path.exists():
            return "missing"
        if not path.is_file():
            raise StoreError(f"{path} is not a file")
    except OSError as exc:  # e.g. a name too long, a path through a file
        raise StoreError(
            f"cannot use {str(path)[:80]!r} as a database file: {exc.strerror}"
        ) from None
    try:
        with path.open("rb") as f:
            header = f.read(len(SQLITE_MAGIC))
    except OSError as exc:
        raise StoreError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not header:
        return "empty"
    if header != SQLITE_MAGIC:
        raise StoreError(f"{path} is not a SQLite database; nothing was changed")
    try:
        conn = sqlite3.connect(readonly_uri(path), uri=True)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot read {path}: {exc}") from None
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        revisions: list[str] = []
        if VERSION_TABLE in tables:
            revisions = [r[0] for r in conn.execute(f"SELECT version_num FROM {VERSION_TABLE}")]
    except sqlite3.Error as exc:
        raise StoreError(f"{path} cannot be read as a SQLite database: {exc}") from None
    finally:
        conn.close()
    return _classify(tables, revisions, str(path))


def identify_server(url: URL) -> str:
    """The same decision for a database server (PostgreSQL), read with a plain connection."""
    where = url.render_as_string(hide_password=True)
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            tables = set(inspect(conn).get_table_names())
            revisions: list[str] = []
            if VERSION_TABLE in tables:
                revisions = list(conn.execute(text(f"SELECT version_num FROM {VERSION_TABLE}")))
                revisions = [r[0] for r in revisions]
    except DBAPIError as exc:
        raise StoreError(f"cannot read the database {where}: {one_line(exc.orig)}") from None
    finally:
        engine.dispose()
    kind = _classify(tables, revisions, where)
    return "missing" if kind == "empty" and not tables else kind


def check_database(url: str | None, *, create: bool) -> str:
    """Identify the database at `url` (see `resolve_url`) without writing to it.

    Returns 'missing', 'empty' or 'fesapp'; raises StoreError for a foreign database, for a
    bad URL, and (with `create=False`) for a database that does not exist yet."""
    from fesapp.store.db import parse_url, resolve_url, sqlite_path

    parsed = parse_url(resolve_url(url))
    path = sqlite_path(parsed)
    kind = identify_sqlite(path) if path is not None else identify_server(parsed)
    if kind == "missing" and not create:
        if path is not None:
            raise StoreError(f"there is no database file {path} (`fesapp db upgrade` creates it)")
        where = parsed.render_as_string(hide_password=True)
        raise StoreError(f"the database {where} has no fesapp schema (`fesapp db upgrade`)")
    return kind
