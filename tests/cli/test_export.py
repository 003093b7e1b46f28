"""`fesapp export SESSION_ID --format F --out DIR --db URL`: files, messages, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import fesapp.cli
from fesapp.cli.export import StderrProgress
from tests.report.builders import CODE, IDENTITY_NAME, build

EPOCH = "1767225600"


@pytest.fixture(scope="module")
def url(tmp_path_factory) -> str:
    session = build(tmp_path_factory.mktemp("cli-store") / "store.db")
    session.store.close()
    return session.url


@pytest.fixture(autouse=True)
def logged_in(monkeypatch) -> None:
    """Exports need a login (see tests/cli/test_report_cli.py for the refusals)."""
    from tests.report.builders import THERAPIST
    from tests.store.factories import PASSWORD

    monkeypatch.setenv("FESAPP_USER", THERAPIST)
    monkeypatch.setenv("FESAPP_PASSWORD", PASSWORD)


def run(*argv: str) -> int:
    return fesapp.cli.main(["export", *argv])


def test_export_command_is_registered() -> None:
    from fesapp.cli.export import FORMATS
    from fesapp.report import FORMATS as LIBRARY_FORMATS

    assert "export" in fesapp.cli.SUBCOMMANDS
    assert FORMATS == LIBRARY_FORMATS  # the CLI keeps a literal copy for a fast --help


@pytest.mark.parametrize(
    ("fmt", "names"),
    [
        ("json", ["session-1.json"]),
        ("csv", [f"session-1-{n}.csv" for n in ("events", "record", "signals", "trials")]),
        ("html", ["session-1.html"]),
        ("pdf", ["session-1.pdf"]),
    ],
)
def test_export_each_format(url, tmp_path, capsys, monkeypatch, fmt, names) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    out = tmp_path / "new"  # created on demand (its parent must exist: see below)
    assert run("1", "--format", fmt, "--out", str(out), "--db", url) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(Path(p).name for p in printed) == names
    assert sorted(p.name for p in out.iterdir()) == names
    for name in names:
        data = (out / name).read_bytes()
        assert IDENTITY_NAME.encode() not in data
        assert (out / name).stat().st_mode & 0o077 == 0  # clinical data: owner only
    if fmt == "json":
        doc = json.loads((out / "session-1.json").read_text())
        assert doc["session"]["patient_code"] == CODE


def test_unknown_session(url, tmp_path, capsys) -> None:
    assert run("9", "--format", "json", "--out", str(tmp_path), "--db", url) == 2
    assert "session 9 does not exist" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_output_not_a_directory(url, tmp_path, capsys) -> None:
    target = tmp_path / "file"
    target.write_text("")
    assert run("1", "--format", "csv", "--out", str(target), "--db", url) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_bad_arguments(url, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        run("1", "--format", "xml", "--out", str(tmp_path), "--db", url)
    assert exc.value.code == 2
    assert "invalid choice: 'xml'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run("one", "--format", "json", "--out", str(tmp_path), "--db", url)
    assert "whole number" in capsys.readouterr().err


def test_progress_is_silent_for_the_first_second(capsys) -> None:
    now = [100.0]
    progress = StderrProgress(clock=lambda: now[0])
    progress(1, 3, "figure voluntary")
    now[0] += 1.5
    progress(2, 3, "figure trials-1")
    assert capsys.readouterr().err == "[2/3] figure trials-1\n"


def test_missing_session_creates_nothing_and_mentions_mock(url, tmp_path, capsys) -> None:
    """Issue 14 item 6: the error did not mention --mock, and an empty database file and the
    --out folder were created for a session that does not exist."""
    out = tmp_path / "reports"
    assert run("9", "--format", "json", "--out", str(out), "--db", url) == 2
    err = capsys.readouterr().err
    assert "session 9 does not exist" in err and "add --mock" in err
    assert not out.exists()
    missing = tmp_path / "nothing-here.db"
    assert run("1", "--format", "json", "--out", str(out), "--db", f"sqlite:///{missing}") == 2
    err = capsys.readouterr().err
    assert "no database file" in err and "add --mock" in err
    assert not missing.exists() and not out.exists()


def test_mock_export_of_a_missing_session_creates_no_demo_database(tmp_path, monkeypatch, capsys):
    demo = tmp_path / "demo.db"
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{demo}")
    out = tmp_path / "reports"
    assert run("3", "--mock", "--format", "csv", "--out", str(out)) == 2
    assert "leave out --mock" in capsys.readouterr().err
    assert not demo.exists() and not out.exists()


@pytest.mark.parametrize("command", ["export", "report"])
def test_a_missing_parent_folder_is_named_and_not_created(url, tmp_path, capsys, command):
    """Issue 22: `--out a/b` with `a` missing is an error naming `a`, for both commands."""
    out = tmp_path / "missing" / "dir"
    argv = (["export", "1"] if command == "export" else ["report", "patient", CODE]) + [
        "--format", "json", "--out", str(out), "--db", url,
    ]  # fmt: skip
    assert fesapp.cli.main(argv) != 0
    err = capsys.readouterr().err
    assert str(tmp_path / "missing") in err and "does not exist" in err, err
    assert not (tmp_path / "missing").exists()
