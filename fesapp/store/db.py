"""Engines: where the database is, and how every connection is set up.

- URL: an explicit `--db URL`, else `$FESAPP_DB`, else a SQLite file `fesapp.db` in
  platformdirs' `user_data_dir("fesapp")`.
- SQLite: the file is created mode 0600 before SQLAlchemy opens it (SQLite gives its -wal and
  -shm files the database file's mode); every connection gets WAL, synchronous FULL and
  foreign keys ON.
- SQLite transactions: the sqlite3 module's own transaction handling is switched off (it would
  run DDL outside any transaction, so a crash during a migration could leave half a schema);
  SQLAlchemy's begin emits `BEGIN IMMEDIATE` instead. Every unit of work, migrations included,
  is then one real transaction that takes the write lock up front: units of work serialize
  (waiting up to the busy timeout) instead of failing later with SQLITE_BUSY when a read turns
  into a write. Readers of the WAL outside the app (backups, `sqlite3`) are not blocked.
- PostgreSQL (`postgresql+psycopg://...`) goes through the same models and migrations.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError

ENV_VAR = "FESAPP_DB"
DB_FILENAME = "fesapp.db"


class StoreError(Exception):
    """A database that cannot be opened or used, with the reason."""


def one_line(error: object) -> str:
    """A driver's message on one line (PostgreSQL's span several, with hints)."""
    return " ".join(str(error).split())


def default_url() -> str:
    from platformdirs import user_data_dir

    return f"sqlite:///{Path(user_data_dir('fesapp')) / DB_FILENAME}"


def resolve_url(url: str | None = None) -> str:
    """The database URL: `url` if given, else $FESAPP_DB, else the per-user SQLite file.

    An explicitly given empty URL (`--db ""`) is refused, not taken as "the default": a typo
    in a script must not silently act on the clinical database."""
    if url is not None:
        if not url.strip():
            raise StoreError("the database URL is empty: give e.g. sqlite:///path/to/fesapp.db")
        return url
    return os.environ.get(ENV_VAR) or default_url()


def parse_url(url: str) -> URL:
    try:
        parsed = make_url(url)
    except ArgumentError as exc:
        raise StoreError(f"{url!r} is not a database URL (e.g. sqlite:///path/to/file.db)") from exc
    if parsed.get_backend_name() not in ("sqlite", "postgresql"):
        raise StoreError(
            f"unsupported database {parsed.get_backend_name()!r}: use sqlite or postgresql"
        )
    if parsed.get_backend_name() == "sqlite" and sqlite_path(parsed) is None:
        raise StoreError(
            f"{url!r} is not a database file (an in-memory database keeps nothing): "
            "give a file, e.g. sqlite:///path/to/fesapp.db"
        )
    return parsed


def sqlite_path(url: str | URL) -> Path | None:
    """The file of a SQLite URL, or None for in-memory SQLite and other databases."""
    parsed = make_url(url) if isinstance(url, str) else url
    if parsed.get_backend_name() != "sqlite":
        return None
    database = parsed.database or ""
    if database in ("", ":memory:") or database.startswith("file:"):
        return None
    if "\x00" in database:
        raise StoreError("the database file name contains a NUL character")
    return Path(database).expanduser()


def ensure_private_file(path: Path) -> None:
    """Create `path` (and its directory) readable by the owner only, if it does not exist."""
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except FileExistsError:
        return
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise StoreError(f"cannot create the database file {path}: {reason}") from None
    os.close(fd)
    os.chmod(path, 0o600)  # the umask may have removed bits but never adds them; be explicit


BUSY_TIMEOUT_MS = 30_000


def _sqlite_on_connect(dbapi_connection: Any, connection_record: Any) -> None:
    dbapi_connection.isolation_level = None  # no implicit BEGIN/COMMIT by the sqlite3 module
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        mode = cursor.fetchone()[0]
        cursor.execute("PRAGMA synchronous=FULL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
    finally:
        cursor.close()
    if str(mode).lower() not in ("wal", "memory"):
        raise StoreError(f"SQLite refused WAL journal mode (got {mode!r})")


def make_engine(url: str | None = None, **options: Any) -> Engine:
    """An Engine for `url` (resolved as in `resolve_url`), with the per-connection settings."""
    parsed = parse_url(resolve_url(url))
    path = sqlite_path(parsed)
    if path is not None:
        ensure_private_file(path)
    engine = create_engine(parsed, **options)
    if parsed.get_backend_name() == "sqlite":
        event.listen(engine, "connect", _sqlite_on_connect)
        event.listen(engine, "begin", _sqlite_begin)
    return engine


def sqlite_writable(path: Path) -> bool:
    """Whether fesapp can write the SQLite file `path` and create its -wal/-shm files beside
    it (a chmod 444 copy, a read-only share or an immutable file cannot). A missing file is
    writable if its folder is (it is created)."""
    if not path.exists():
        return True
    folder = path.parent
    return _may_write(path, os.W_OK) and _may_write(folder, os.W_OK | os.X_OK)


def _may_write(path: Path, mode: int) -> bool:
    """os.access, and at least one write permission bit: access() is true for root whatever
    the bits say, and a file without write bits is meant read-only for every user."""
    try:
        bits = path.stat().st_mode & 0o222
    except OSError:
        return False
    return bits != 0 and os.access(path, mode)


def readonly_uri(path: Path) -> str:
    """A `file:` URI that reads `path` without writing a byte.

    With no -wal file beside it the database is wholly in the main file (a cleanly closed
    database; a process that has it open keeps its -wal): it is read as immutable, so SQLite
    creates no -wal/-shm files, which a read-only share would not allow and which, left
    behind read-only beside a chmod 444 copy, would break a later writable open. With a -wal
    file (a writer may be active) SQLite's read-only mode reads it through the -shm file."""
    uri = f"{path.resolve().as_uri()}?mode=ro"
    if not path.with_name(f"{path.name}-wal").exists():
        uri += "&immutable=1"
    return uri


def make_readonly_engine(url: str | None = None) -> Engine:
    """An Engine that cannot write: SQLite through a read-only `file:` URI (no WAL switch, no
    pragma that writes, no file created); other databases as `create_engine` gives them."""
    parsed = parse_url(resolve_url(url))
    path = sqlite_path(parsed)
    if path is None:
        return create_engine(parsed)
    uri = readonly_uri(path)
    engine = create_engine("sqlite://", creator=lambda: sqlite3.connect(uri, uri=True))
    event.listen(engine, "connect", _sqlite_readonly_connect)
    return engine


def _sqlite_readonly_connect(dbapi_connection: Any, connection_record: Any) -> None:
    dbapi_connection.isolation_level = None  # no implicit BEGIN: reads only
    dbapi_connection.execute("PRAGMA query_only=ON")  # defence in depth; mode=ro already


def _sqlite_begin(connection: Any) -> None:
    connection.exec_driver_sql("BEGIN IMMEDIATE")
