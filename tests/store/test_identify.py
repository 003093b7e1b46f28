"""A database that is not fesapp's is refused before anything writes to it (issue 12, item 9).

SQLite's file format (https://sqlite.org/fileformat.html, "1.3 The Database Header"): byte 18-19
are the write/read versions, 2 for WAL; a WAL switch rewrites them. Hashing the whole file (and
checking that no -wal/-shm file appears) proves nothing was written.
"""

from __future__ import annotations

import hashlib
import sqlite3
from pathlib import Path

import pytest

from fesapp.store import StoreError, open_store, status
from fesapp.store.identify import check_database, identify_sqlite


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _foreign(tmp_path: Path) -> Path:
    path = tmp_path / "other.sqlite"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT)")
    conn.execute("INSERT INTO notes (text) VALUES ('keep me')")
    conn.commit()
    conn.close()
    return path


def _assert_untouched(path: Path, before: str) -> None:
    assert _digest(path) == before
    assert not Path(f"{path}-wal").exists() and not Path(f"{path}-shm").exists()


@pytest.mark.parametrize("how", ["open_store", "status", "open_store_no_migrate"])
def test_a_foreign_sqlite_file_is_refused_unchanged(tmp_path, how) -> None:
    path = _foreign(tmp_path)
    before = _digest(path)
    assert path.read_bytes()[18:20] == b"\x01\x01"  # rollback journal, not WAL
    url = f"sqlite:///{path}"
    with pytest.raises(StoreError, match=r"not a fesapp database.*notes.*nothing was changed"):
        if how == "status":
            status(url)
        else:
            open_store(url, migrate=how == "open_store")
    _assert_untouched(path, before)


def test_a_file_that_is_not_sqlite_is_refused_unchanged(tmp_path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("dear diary\n")
    with pytest.raises(StoreError, match="not a SQLite database"):
        open_store(f"sqlite:///{path}")
    assert path.read_text() == "dear diary\n"


def test_a_table_named_like_ours_is_not_enough(tmp_path) -> None:
    path = tmp_path / "x.db"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE alembic_version (version_num VARCHAR(32) PRIMARY KEY)")
    conn.execute("INSERT INTO alembic_version VALUES ('abc123')")
    conn.execute("CREATE TABLE sessions (id INTEGER)")
    conn.commit()
    conn.close()
    before = _digest(path)
    with pytest.raises(StoreError, match="not a fesapp database"):
        open_store(f"sqlite:///{path}")
    _assert_untouched(path, before)


def test_ours_empty_and_missing_are_told_apart(tmp_path) -> None:
    path = tmp_path / "ours.db"
    assert identify_sqlite(path) == "missing"
    path.touch()
    assert identify_sqlite(path) == "empty"
    open_store(f"sqlite:///{path}").close()
    assert identify_sqlite(path) == "fesapp"
    assert check_database(f"sqlite:///{path}", create=False) == "fesapp"


def test_create_false_creates_no_file(tmp_path) -> None:
    path = tmp_path / "deeper" / "none.db"
    with pytest.raises(StoreError, match="no database file"):
        open_store(f"sqlite:///{path}", create=False)
    assert not path.parent.exists()


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:", "", "   "])
def test_in_memory_and_empty_urls_are_refused(url) -> None:
    with pytest.raises(StoreError, match=r"in-memory|empty"):
        open_store(url)
