"""`fesapp db upgrade|check`."""

from __future__ import annotations

import os
import sqlite3

import pytest

import fesapp.cli
from fesapp.store.migrate import head_revision


@pytest.fixture(autouse=True)
def only_store_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    # Other subcommands are not needed here; keeps these tests independent of them.
    monkeypatch.setattr(fesapp.cli, "SUBCOMMANDS", ("db", "user"))


def test_check_empty_then_upgrade_then_ok(tmp_path, capsys) -> None:
    url = f"sqlite:///{tmp_path / 'x.db'}"
    assert fesapp.cli.main(["db", "check", "--db", url]) == 2
    assert "no database file" in capsys.readouterr().err
    assert not (tmp_path / "x.db").exists()  # check never creates a database
    (tmp_path / "x.db").touch(mode=0o600)
    assert fesapp.cli.main(["db", "check", "--db", url]) == 1
    out = capsys.readouterr().out
    assert "revision:  none" in out and "NOT OK" in out
    assert fesapp.cli.main(["db", "upgrade", "--db", url]) == 0
    assert head_revision() in capsys.readouterr().out
    assert fesapp.cli.main(["db", "check", "--db", url]) == 0
    out = capsys.readouterr().out
    assert f"{head_revision()} (head, up to date)" in out
    assert "integrity: ok" in out and "file mode: 0600" in out and "status:    ok" in out


def test_db_from_environment(tmp_path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    path = tmp_path / "env.db"
    monkeypatch.setenv("FESAPP_DB", f"sqlite:///{path}")
    assert fesapp.cli.main(["db", "upgrade"]) == 0
    assert path.exists()


def test_check_fails_on_readable_file(tmp_path, capsys) -> None:
    path = tmp_path / "x.db"
    url = f"sqlite:///{path}"
    assert fesapp.cli.main(["db", "upgrade", "--db", url]) == 0
    os.chmod(path, 0o644)
    assert fesapp.cli.main(["db", "check", "--db", url]) == 1
    assert "READABLE BY OTHERS" in capsys.readouterr().out


def test_check_fails_on_damaged_database(tmp_path, capsys) -> None:
    path = tmp_path / "x.db"
    url = f"sqlite:///{path}"
    assert fesapp.cli.main(["db", "upgrade", "--db", url]) == 0
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA journal_mode=DELETE")
        conn.execute("CREATE TABLE filler (x TEXT)")
        conn.executemany("INSERT INTO filler VALUES (?)", [("y" * 500,) for _ in range(400)])
        conn.execute("CREATE INDEX ix_filler ON filler (x)")
    page = 4096
    with open(path, "r+b") as f:  # scribble over a page in the middle of the file
        size = f.seek(0, 2)
        f.seek((size // page // 2) * page + 100)
        f.write(b"\xa5" * 600)
    assert fesapp.cli.main(["db", "check", "--db", url]) == 1
    out = capsys.readouterr().out
    assert "malformed" in out and "status:    NOT OK" in out


def test_unreadable_file_is_a_clear_error(tmp_path, capsys) -> None:
    path = tmp_path / "x.db"
    path.write_bytes(b"this is not a database" * 100)
    before = path.read_bytes()
    assert fesapp.cli.main(["db", "check", "--db", f"sqlite:///{path}"]) == 2
    assert "is not a SQLite database; nothing was changed" in capsys.readouterr().err
    assert fesapp.cli.main(["db", "upgrade", "--db", f"sqlite:///{path}"]) == 2
    assert "is not a SQLite database; nothing was changed" in capsys.readouterr().err
    assert path.read_bytes() == before


def test_bad_url_is_a_usage_error(capsys) -> None:
    assert fesapp.cli.main(["db", "check", "--db", "mysql://nope/x"]) == 2
    assert "unsupported database" in capsys.readouterr().err


def test_check_marks_and_reports_sessions_of_dead_processes(tmp_path, capsys) -> None:
    """Issue 12 item 8: a crashed session stayed 'running' forever."""
    import subprocess
    import sys

    from fesapp.store import Actor, open_store
    from fesapp.store.models import TherapySession
    from tests.store.factories import PASSWORD, example_limits

    url = f"sqlite:///{tmp_path / 'x.db'}"
    system = Actor.system("test")
    with open_store(url) as store:
        with store.unit_of_work(system) as repo:
            repo.create_therapist("tess", PASSWORD, "therapist")
            repo.set_limits(repo.create_patient("P-001").id, example_limits())
        tess = store.authenticate("tess", PASSWORD)
        with store.unit_of_work(tess) as repo:
            live = repo.start_session(1, {}).id
            dead = repo.start_session(1, {}).id
        child = subprocess.Popen([sys.executable, "-c", "pass"])
        child.wait()
        with store.unit_of_work(system) as repo:
            repo.db.get(TherapySession, dead).owner_pid = child.pid
    assert fesapp.cli.main(["db", "check", "--db", url]) == 0
    out = capsys.readouterr().out
    assert f"marked interrupted: {dead}" in out
    assert f"session {live} is running (process {os.getpid()}" in out
    with open_store(url) as store, store.unit_of_work(system) as repo:
        assert repo.get_session(dead).status == "interrupted"
        assert repo.get_session(live).status == "running"
    assert fesapp.cli.main(["db", "check", "--db", url]) == 0
    assert "marked interrupted" not in capsys.readouterr().out


def test_check_flags_the_public_demo_password_in_a_clinical_database(tmp_path, capsys) -> None:
    """An older fesapp could seed `demo`/`demo-password` into any database (issue 12 item 6)."""
    from fesapp.demo import DEMO_PASSWORD
    from fesapp.store import Actor, open_store

    url = f"sqlite:///{tmp_path / 'x.db'}"
    with open_store(url) as store, store.unit_of_work(Actor.system("old-fesapp")) as repo:
        repo.create_therapist("demo", DEMO_PASSWORD, "admin")
        repo.create_therapist("root", "root has a long secret", "admin")
    assert fesapp.cli.main(["db", "check", "--db", url]) == 1
    out = capsys.readouterr().out
    assert "'demo' has the public demo password" in out and "NOT OK" in out
    with open_store(url) as store, store.unit_of_work(Actor.system("t")) as repo:
        repo.set_active("demo", False)
    assert fesapp.cli.main(["db", "check", "--db", url]) == 0
