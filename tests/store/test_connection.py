"""Connections: URL resolution, SQLite pragmas on every connection, private file modes."""

from __future__ import annotations

import stat
import threading

import pytest
from sqlalchemy import text

from fesapp.store import Actor, StoreError, open_store, resolve_url
from fesapp.store.db import ENV_VAR, default_url, make_engine
from tests.store.factories import FAST_HASHER


def test_url_precedence(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert resolve_url() == default_url()
    assert default_url().startswith("sqlite:///") and default_url().endswith("fesapp.db")
    assert str(tmp_path) in default_url()  # platformdirs' user data directory
    monkeypatch.setenv(ENV_VAR, "sqlite:///from-env.db")
    assert resolve_url() == "sqlite:///from-env.db"
    assert resolve_url("sqlite:///explicit.db") == "sqlite:///explicit.db"


@pytest.mark.parametrize("url", ["not a url", "mysql://x/y"])
def test_bad_urls_are_refused_clearly(url: str) -> None:
    with pytest.raises(StoreError, match=r"URL|unsupported"):
        make_engine(url)


def test_every_sqlite_connection_gets_wal_full_sync_foreign_keys(tmp_path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'a.db'}")
    try:
        conns = [engine.raw_connection() for _ in range(3)]  # distinct DBAPI connections
        for conn in conns:
            cursor = conn.cursor()
            for pragma, expected in (
                ("journal_mode", "wal"),
                ("synchronous", 2),
                ("foreign_keys", 1),
            ):
                cursor.execute(f"PRAGMA {pragma}")
                assert cursor.fetchone()[0] == expected, pragma  # synchronous 2 = FULL
            cursor.close()
        for conn in conns:
            conn.close()
    finally:
        engine.dispose()


def test_sqlite_units_of_work_are_real_transactions(tmp_path) -> None:
    """DDL included: the sqlite3 module's implicit transaction handling is off."""
    engine = make_engine(f"sqlite:///{tmp_path / 'a.db'}")
    try:
        with pytest.raises(RuntimeError), engine.begin() as conn:
            conn.execute(text("CREATE TABLE t (x INTEGER)"))
            assert conn.connection.dbapi_connection.in_transaction
            raise RuntimeError("roll back")
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM sqlite_master")).scalar() == 0
    finally:
        engine.dispose()


def test_database_and_wal_files_are_private(tmp_path) -> None:
    import os

    old_umask = os.umask(0)  # the most permissive umask: the store must not rely on it
    path = tmp_path / "new" / "fesapp.db"
    store = open_store(f"sqlite:///{path}", hasher=FAST_HASHER)
    try:
        with store.unit_of_work(Actor.system("test")) as repo:
            repo.create_patient("P-1")
        conn = store.engine.connect()  # keep the WAL and SHM files open
        conn.execute(text("SELECT count(*) FROM patients")).scalar()
        for p in (path, path.with_name("fesapp.db-wal"), path.with_name("fesapp.db-shm")):
            assert p.exists(), p
            assert stat.S_IMODE(p.stat().st_mode) & 0o077 == 0, (p, oct(p.stat().st_mode))
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
        conn.close()
    finally:
        store.close()
        os.umask(old_umask)


def test_foreign_keys_are_enforced(store) -> None:
    from sqlalchemy.exc import IntegrityError

    from fesapp.store.models import PatientIdentity

    with pytest.raises(IntegrityError), store.unit_of_work(Actor.system("test")) as repo:
        repo.db.add(PatientIdentity(patient_id=12345, full_name="nobody"))
        repo.db.flush()


def test_repository_refuses_other_threads_and_reuse(store) -> None:
    errors: list[Exception] = []
    with store.unit_of_work(Actor.system("test")) as repo:
        worker = threading.Thread(target=lambda: _capture(errors, repo.list_patients))
        worker.start()
        worker.join()
    assert len(errors) == 1 and "thread" in str(errors[0])
    with pytest.raises(RuntimeError, match="unit of work is over"):
        repo.list_patients()


def test_units_of_work_on_several_threads(store) -> None:
    errors: list[Exception] = []

    def work(i: int) -> None:
        with store.unit_of_work(Actor.system("test")) as repo:
            repo.create_patient(f"T-{i}")

    threads = [threading.Thread(target=_capture, args=(errors, work, i)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    with store.unit_of_work(Actor.system("test")) as repo:
        assert [p.code for p in repo.list_patients()] == ["T-0", "T-1", "T-2", "T-3"]


def _capture(errors: list[Exception], fn, *args) -> None:
    try:
        fn(*args)
    except Exception as exc:
        errors.append(exc)
