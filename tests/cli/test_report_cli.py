"""`fesapp report patient CODE`: three headless mock sessions of one patient give a progress
report with three sessions in every format; exports need a valid login and are audited."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

import fesapp.cli
from fesapp.demo import DEMO_ENV, DEMO_PATIENT, DEMO_USERNAME
from fesapp.store import Actor, open_store
from tests.report.pdftext import pdf_text

EPOCH = "1767225600"


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> str:
    """A demo database with three `fesapp session --mock` runs (the demo patient each time)."""
    url = f"sqlite:///{tmp_path_factory.mktemp('demo') / 'demo.db'}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(DEMO_ENV, url)
        for _ in range(3):
            assert fesapp.cli.main(["session", "--mock", "--trials", "2", "--no-ramp"]) == 0
    return url


@pytest.fixture
def as_demo(demo, monkeypatch) -> str:
    monkeypatch.setenv(DEMO_ENV, demo)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    monkeypatch.delenv("FESAPP_USER", raising=False)
    monkeypatch.delenv("FESAPP_PASSWORD", raising=False)
    return demo


def report(*argv: str) -> int:
    return fesapp.cli.main(["report", "patient", *argv])


def _exports(url: str) -> list:
    with open_store(url) as store, store.unit_of_work(Actor.system("test")) as repo:
        return [(a.actor, a.field, json.loads(a.new_value)) for a in repo.audit_entries("export")]


def test_json_has_three_sessions_with_dose_errors_and_k(as_demo, tmp_path, capsys) -> None:
    assert report(DEMO_PATIENT, "--mock", "--format", "json", "--out", str(tmp_path)) == 0
    [printed] = capsys.readouterr().out.split()
    doc = json.loads(Path(printed).read_text())
    assert doc["patient"]["code"] == DEMO_PATIENT
    sessions = doc["sessions"]
    assert len(sessions) == 3
    for s in sessions:
        assert s["status"] == "completed" and s["final_trial"] == 2
        assert s["voluntary_error_deg"] > s["final_error_deg"] > 0  # stimulation helped
        assert s["voluntary_error_intent_deg"] > 0 and s["final_error_intent_deg"] > 0
        assert s["k"] > 0 and 0 < s["T_s"] < 10
        dose = s["dose"]
        assert dose["stimulated_repetitions"] == 2 and dose["stimulated_time_s"] > 0
        assert dose["total_charge_uc"] > 0 and dose["channels"][0]["channel"] == 1
        assert 0 < dose["max_pulse_width_us"] <= 400 and 0 < dose["max_current_ma"] <= 40


@pytest.mark.parametrize("fmt", ["csv", "html", "pdf"])
def test_every_other_format_has_the_three_sessions(as_demo, tmp_path, capsys, fmt) -> None:
    assert report(DEMO_PATIENT, "--mock", "--format", fmt, "--out", str(tmp_path)) == 0
    paths = [Path(p) for p in capsys.readouterr().out.split()]
    assert all(p.parent == tmp_path for p in paths)
    if fmt == "csv":
        rows = list(csv.DictReader(io.StringIO(paths[0].read_text())))
        assert len(rows) == 3
        for r in rows:
            for column in ("voluntary_error_deg", "final_error_deg", "k", "total_charge_uc"):
                assert float(r[column]) > 0, column
    elif fmt == "html":
        html = paths[0].read_text()
        assert html.count("<h3>Session ") == 3 and "Voluntary-only error [deg]" in html
    else:
        text = pdf_text(paths[0].read_bytes())
        assert sum(f"Session {i}," in text for i in (1, 2, 3)) == 3
        assert "Voluntary-only error [deg]" in text


def test_mock_export_is_audited_as_the_demo_account(as_demo, tmp_path) -> None:
    before = len(_exports(as_demo))
    assert report(DEMO_PATIENT, "--mock", "--format", "json", "--out", str(tmp_path)) == 0
    rows = _exports(as_demo)
    assert len(rows) == before + 1
    actor, field, value = rows[-1]
    assert (actor, field, value["format"]) == (DEMO_USERNAME, "patient_report", "json")
    assert value["out_dir"] == str(tmp_path.resolve())


def test_export_without_a_login_is_refused_and_writes_nothing(as_demo, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    before = _exports(as_demo)
    for argv in (
        ["report", "patient", DEMO_PATIENT],
        ["export", "1"],
    ):
        assert fesapp.cli.main([*argv, "--db", as_demo, "--format", "json", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "this needs a login to export: set FESAPP_USER and FESAPP_PASSWORD" in err
        assert "Traceback" not in err
    assert not out.exists()
    assert _exports(as_demo) == before


def test_wrong_password_is_refused(as_demo, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("FESAPP_USER", DEMO_USERNAME)
    monkeypatch.setenv("FESAPP_PASSWORD", "not-the-password")
    out = tmp_path / "out"
    assert report(DEMO_PATIENT, "--db", as_demo, "--format", "csv", "--out", str(out)) == 2
    assert "login failed: Unknown user name or wrong password." in capsys.readouterr().err
    assert not out.exists()


def test_login_from_the_environment_and_from_a_prompt(as_demo, tmp_path, monkeypatch) -> None:
    from fesapp.demo import DEMO_PASSWORD

    monkeypatch.setenv("FESAPP_USER", DEMO_USERNAME)
    monkeypatch.setenv("FESAPP_PASSWORD", DEMO_PASSWORD)
    assert report(DEMO_PATIENT, "--db", as_demo, "--format", "json", "--out", str(tmp_path)) == 0
    monkeypatch.delenv("FESAPP_USER")
    monkeypatch.delenv("FESAPP_PASSWORD")
    monkeypatch.setattr("sys.stdin", io.StringIO(f"{DEMO_USERNAME}\n"))
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("getpass.getpass", lambda prompt="", stream=None: DEMO_PASSWORD)
    assert report(DEMO_PATIENT, "--db", as_demo, "--format", "csv", "--out", str(tmp_path)) == 0
    assert [r[2]["format"] for r in _exports(as_demo)[-2:]] == ["json", "csv"]


def test_database_without_accounts_cannot_export(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.delenv("FESAPP_USER", raising=False)
    url = f"sqlite:///{tmp_path / 'empty.db'}"
    open_store(url).close()
    assert report("P-1", "--db", url, "--format", "json", "--out", str(tmp_path / "o")) == 2
    assert "this database has none" in capsys.readouterr().err


def test_unknown_patient_and_both_db_and_mock(as_demo, tmp_path, capsys) -> None:
    assert report("NOPE", "--mock", "--format", "json", "--out", str(tmp_path / "o")) == 2
    assert "no patient with code 'NOPE'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    args = ("DEMO-001", "--mock", "--db", as_demo, "--format", "json", "--out", str(tmp_path))
    assert report(*args) == 2
    assert "either --db or --mock" in capsys.readouterr().err


def test_cli_session_export_is_audited(as_demo, tmp_path, capsys) -> None:
    before = len(_exports(as_demo))
    assert (
        fesapp.cli.main(["export", "2", "--mock", "--format", "csv", "--out", str(tmp_path)]) == 0
    )
    actor, field, value = _exports(as_demo)[before]
    assert (actor, field, len(value["files"])) == (DEMO_USERNAME, "session_report", 4)
