"""The public demo account never lands in a clinical database (issue 12, item 6).

Before: `fesapp db upgrade --db X` then `fesapp session --mock --db X` created `demo` /
`demo-password` as an admin in X, and on a database with accounts it failed with a traceback.
"""

from __future__ import annotations

import hashlib
import sqlite3
from pathlib import Path

import pytest

from fesapp.cli import main
from fesapp.demo import DEMO_USERNAME, open_demo_store
from fesapp.store import Actor, open_store
from tests.store.factories import PASSWORD, example_limits

SYSTEM = Actor.system("test")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _accounts(path: Path) -> list[str]:
    conn = sqlite3.connect(path)
    try:
        return [r[0] for r in conn.execute("SELECT username FROM therapists ORDER BY username")]
    finally:
        conn.close()


@pytest.fixture
def clinical(tmp_path) -> Path:
    path = tmp_path / "clinic.db"
    assert main(["db", "upgrade", "--db", f"sqlite:///{path}"]) == 0
    return path


def test_mock_session_on_an_upgraded_database_creates_no_demo_account(clinical, capsys):
    before = _digest(clinical)
    url = f"sqlite:///{clinical}"
    assert main(["session", "--mock", "--trials", "1", "--no-ramp", "--db", url]) == 2
    err = capsys.readouterr().err
    assert "not the demo database" in err and "Traceback" not in err
    assert _accounts(clinical) == [] and _digest(clinical) == before


def test_mock_session_on_a_database_with_accounts_needs_a_real_login(
    clinical, monkeypatch, capsys
) -> None:
    url = f"sqlite:///{clinical}"
    with open_store(url) as store, store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist("tess", PASSWORD, "therapist")
        repo.set_limits(repo.create_patient("P-017").id, example_limits())
    argv = ["session", "--mock", "--trials", "1", "--no-ramp", "--db", url, "--patient", "P-017"]
    monkeypatch.delenv("FESAPP_USER", raising=False)
    monkeypatch.delenv("FESAPP_PASSWORD", raising=False)
    assert main(argv) == 2
    assert "FESAPP_USER and FESAPP_PASSWORD" in capsys.readouterr().err
    monkeypatch.setenv("FESAPP_USER", "tess")
    monkeypatch.setenv("FESAPP_PASSWORD", "wrong password!")
    assert main(argv) == 2
    assert "login failed" in capsys.readouterr().err
    monkeypatch.setenv("FESAPP_PASSWORD", PASSWORD)
    assert main([*argv[:-2], "--patient", "P-999"]) == 2
    assert "no patient with code 'P-999'" in capsys.readouterr().err
    assert main(argv) == 0
    assert _accounts(clinical) == ["tess"]  # still no demo account
    with open_store(url) as store, store.unit_of_work(SYSTEM) as repo:
        [session] = repo.list_sessions(repo.get_patient_by_code("P-017").id)
        assert session.therapist.username == "tess" and session.status == "completed"


def test_the_demo_database_is_marked_and_reopened(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'd.db'}"
    store, actor, _ = open_demo_store(url)
    store.close()
    assert actor.username == DEMO_USERNAME
    store, actor2, _ = open_demo_store(url)  # reopened: the marker says demo
    store.close()
    assert actor2 == actor


def test_the_clinical_ui_refuses_the_demo_database_and_mock_refuses_a_clinical_one(
    tmp_path, clinical, capsys
) -> None:
    demo = f"sqlite:///{tmp_path / 'd.db'}"
    open_demo_store(demo)[0].close()
    assert main(["--db", demo]) == 2
    assert "is the demo database" in capsys.readouterr().err
    assert main(["--mock", "--db", f"sqlite:///{clinical}"]) == 2
    assert "not the demo database" in capsys.readouterr().err
    assert DEMO_USERNAME not in _accounts(clinical)
