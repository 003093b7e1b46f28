"""A read-only copy of a database (chmod 444, or a read-only folder such as a share) is read by
the commands that only read, without writing a byte and without a migration attempt; commands
that write refuse it in one line; a schema older than the code is named (issue 14 follow-up).

As root, permission bits do not stop writes, so the copy is also made immutable (chattr +i);
where that is impossible the test is skipped rather than passing on a writable file."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from fesapp.cli import main
from fesapp.demo import DEMO_ENV, DEMO_PATIENT
from fesapp.report.patient_export import READ_ONLY_AUDIT
from fesapp.store import Actor, ReadOnlyStore, open_store
from tests.cli.clinic import CODE, THERAPIST, login, make_clinic


def _lock(path: Path, mode: int) -> None:
    path.chmod(mode)
    if os.geteuid() == 0:
        done = subprocess.run(["chattr", "+i", str(path)], capture_output=True)
        if done.returncode != 0:
            pytest.skip(f"running as root and cannot make {path} immutable: {done.stderr!r}")


def _unlock(path: Path) -> None:
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", str(path)], capture_output=True)
    path.chmod(0o700 if path.is_dir() else 0o600)


@pytest.fixture
def read_only_copy(tmp_path):
    """make(source, folder_too=False) -> the URL of a chmod 444 copy (in a chmod 555 folder)."""
    locked: list[Path] = []

    def make(source: Path, folder_too: bool = False) -> str:
        folder = tmp_path / ("share" if folder_too else "copy")
        folder.mkdir()
        copy = folder / source.name
        shutil.copy(source, copy)
        _lock(copy, 0o444)
        locked.append(copy)
        if folder_too:
            _lock(folder, 0o555)
            locked.append(folder)
        return f"sqlite:///{copy}"

    yield make
    for path in reversed(locked):
        _unlock(path)


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def demo_source(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("demo") / "demo.db"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(DEMO_ENV, f"sqlite:///{path}")
        assert main(["session", "--mock", "--trials", "1", "--no-ramp"]) == 0
    return path


@pytest.mark.parametrize("folder_too", [False, True], ids=["chmod-444-file", "read-only-share"])
def test_export_report_and_check_read_a_read_only_copy_and_write_nothing(
    demo_source, read_only_copy, tmp_path, capsys, monkeypatch, folder_too
):
    url = read_only_copy(demo_source, folder_too)
    folder = Path(url.removeprefix("sqlite:///")).parent
    before = _digest(folder)
    monkeypatch.setenv(DEMO_ENV, url)
    out = tmp_path / "out"
    assert main(["export", "1", "--mock", "--format", "json", "--out", str(out)]) == 0
    assert json.loads((out / "session-1.json").read_text())["session"]["id"] == 1
    assert "read-only" in capsys.readouterr().err
    argv = ["report", "patient", DEMO_PATIENT, "--mock", "--format", "csv", "--out", str(out)]
    assert main(argv) == 0
    # the exports' audit records, which the database cannot take, are beside the files
    records = [json.loads(x) for x in (out / READ_ONLY_AUDIT).read_text().splitlines()]
    assert [(r["export"], r["actor"], r["database_read_only"]) for r in records] == [
        ("session_report", "demo", True),
        ("patient_report", "demo", True),
    ]
    capsys.readouterr()
    assert main(["db", "check", "--db", url]) == 1  # 0444 is readable by others: NOT OK
    text = capsys.readouterr().out
    assert "integrity: ok" in text and "sessions:  none running" in text
    # a command that writes refuses it in one line
    assert main(["session", "--mock", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "read-only" in err and len(err.strip().splitlines()) == 1
    assert _digest(folder) == before  # no byte changed, no -wal/-shm file created


def test_a_login_on_a_read_only_copy_and_changes_refused(tmp_path, read_only_copy, capsys,
                                                         monkeypatch):  # fmt: skip
    url = read_only_copy(Path(make_clinic(tmp_path / "clinic.db").removeprefix("sqlite:///")))
    login(monkeypatch, THERAPIST)
    assert main(["patient", "list", "--db", url]) == 0
    assert capsys.readouterr().out.startswith(CODE)
    assert main(["patient", "archive", CODE, "--db", url]) == 2
    err = capsys.readouterr().err
    assert "read-only" in err and "not saved" in err and "Traceback" not in err
    monkeypatch.setenv("FESAPP_PASSWORD", "wrong-password-123")
    assert main(["patient", "list", "--db", url]) == 2
    assert "login failed" in capsys.readouterr().err
    with open_store(url, read_only=True) as store:
        assert store.read_only and store.url == url
        with pytest.raises(ReadOnlyStore), store.unit_of_work(Actor.system("t")) as repo:
            repo.create_patient("P-999")


def test_a_read_only_copy_with_an_older_schema_is_named_not_migrated(
    demo_source, read_only_copy, tmp_path, capsys, monkeypatch
):
    from fesapp.store.db import make_engine
    from fesapp.store.migrate import downgrade_engine

    old = tmp_path / "old" / "demo.db"
    old.parent.mkdir()
    shutil.copy(demo_source, old)
    engine = make_engine(f"sqlite:///{old}")
    downgrade_engine(engine, "0003")
    engine.dispose()
    url = read_only_copy(old)
    before = _digest(Path(url.removeprefix("sqlite:///")).parent)
    monkeypatch.setenv(DEMO_ENV, url)
    code = main(["export", "1", "--mock", "--format", "json", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "revision 0003, older than this fesapp" in err and "fesapp db upgrade" in err
    assert not (tmp_path / "o").exists()
    assert _digest(Path(url.removeprefix("sqlite:///")).parent) == before


def test_no_write_bits_means_read_only_even_where_access_says_yes(tmp_path, monkeypatch):
    """Issue 22: os.access is true for root whatever the bits; the bits decide."""
    from fesapp.store.db import sqlite_writable

    db = tmp_path / "copy.db"
    db.write_bytes(b"")
    monkeypatch.setattr(os, "access", lambda *a, **k: True)  # what root is told
    db.chmod(0o444)
    try:
        assert not sqlite_writable(db)
        db.chmod(0o644)
        assert sqlite_writable(db)
        tmp_path.chmod(0o555)  # a read-only share
        assert not sqlite_writable(db)
    finally:
        tmp_path.chmod(0o700)
        db.chmod(0o600)


def test_a_chmod_444_copy_is_not_written_by_root_either(tmp_path, capsys, monkeypatch):
    """Issue 22: without chattr, as whoever runs the tests (root on the bench machines): the
    permission bits alone make the copy read-only; archive is refused, no byte changes."""
    folder = tmp_path / "copy"
    folder.mkdir()
    copy = Path(make_clinic(folder / "clinic.db").removeprefix("sqlite:///"))
    copy.chmod(0o444)
    before = _digest(folder)
    try:
        login(monkeypatch, THERAPIST)
        assert main(["patient", "archive", CODE, "--db", f"sqlite:///{copy}"]) == 2
        assert "read-only" in capsys.readouterr().err
        assert _digest(folder) == before
    finally:
        copy.chmod(0o600)
