"""The top-level catch-all of `fesapp` (fesapp.cli.crash): an unexpected exception is one line
naming the log file that holds the traceback, a distinct exit code, and a running session is
stored as aborted; Ctrl+C exits 130 without a traceback."""

import stat

import pytest

import fesapp.cli.session as session_cli
from fesapp.cli import crash, main


@pytest.fixture
def demo(tmp_path, monkeypatch):
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    monkeypatch.setenv(crash.LOG_DIR_ENV, str(tmp_path / "logs"))
    return tmp_path


def _statuses(path):
    from fesapp.store import Actor, open_store

    with open_store(f"sqlite:///{path}") as store, store.unit_of_work(Actor.system("t")) as repo:
        return [(s.status, s.end_reason) for s in repo.list_sessions(1)]


def _fail_on_first_stimulated_trial(exc):
    real = session_cli._line

    def line(summary, *rest):
        real(summary, *rest)
        if not summary.voluntary:
            raise exc

    return line


def test_internal_error_is_one_line_with_a_log_and_the_session_stored_aborted(
    demo, capsys, monkeypatch
):
    boom = RuntimeError("unexpected\nthing")
    monkeypatch.setattr(session_cli, "_line", _fail_on_first_stimulated_trial(boom))
    code = main(["session", "--mock", "--trials", "3", "--no-ramp"])
    err = capsys.readouterr().err
    assert code == crash.EXIT_INTERNAL and code not in (0, 1, 2, 3)
    log = demo / "logs" / crash.LOG_NAME
    assert err.strip().splitlines() == [
        f"fesapp: internal error: RuntimeError: unexpected thing; details written to {log}"
    ]
    assert "Traceback" not in err
    text = log.read_text()
    assert "Traceback" in text and "RuntimeError: unexpected" in text and "command=session" in text
    assert stat.S_IMODE(log.stat().st_mode) == 0o600
    ((status, reason),) = _statuses(demo / "demo.db")
    assert status == "aborted" and "error" in reason
    # a second crash is appended, the first kept
    main(["session", "--mock", "--trials", "3", "--no-ramp"])
    capsys.readouterr()
    assert log.read_text().count("RuntimeError: unexpected") == 2


def test_keyboard_interrupt_exits_130_quietly_and_stores_the_session_aborted(
    demo, capsys, monkeypatch
):
    monkeypatch.setattr(session_cli, "_line", _fail_on_first_stimulated_trial(KeyboardInterrupt()))
    assert main(["session", "--mock", "--trials", "3", "--no-ramp"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "fesapp: interrupted"
    assert not (demo / "logs").exists()
    ((status, _),) = _statuses(demo / "demo.db")
    assert status == "aborted"


def test_an_unwritable_log_still_gives_one_line(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(crash.LOG_DIR_ENV, str(blocker / "logs"))  # a folder inside a file
    monkeypatch.setattr("fesapp.cli.bank.register", _raising_register)
    assert main(["--version"]) == crash.EXIT_INTERNAL
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("fesapp: internal error: ZeroDivisionError") and "could not" in err


def _raising_register(sub):
    raise ZeroDivisionError("division by zero")
