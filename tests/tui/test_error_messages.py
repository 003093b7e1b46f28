"""An unexpected error in the TUI is a sentence naming what failed and the crash log, with the
traceback in that log (issue 21, item 4); an expected error keeps its own sentence and writes no
log. Each test injects the error into one worker or handler path."""

from __future__ import annotations

from pathlib import Path

import pytest

from fesapp.crashlog import LOG_DIR_ENV, LOG_NAME
from fesapp.session.setup import SessionConfigError
from fesapp.session.state import State
from fesapp.tui.screens.live import LiveSessionScreen
from fesapp.tui.screens.new_session import NewSessionScreen
from tests.tui.conftest import login, sync, until
from tests.tui.test_history_export import REPORTS, recorded_session
from tests.tui.test_session_flows import HoldTrial, calibrate, open_live_session

SIZE = (120, 45)
RAW = "bad value(s) in fds_to_keep"  # what the TUI showed before: the exception's own text


@pytest.fixture
def crash_log(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv(LOG_DIR_ENV, str(tmp_path / "logs"))
    return tmp_path / "logs" / LOG_NAME


def notifications(app) -> list[str]:
    return [str(n.message) for n in app._notifications]


def shown(app) -> str:
    """Every text the screen and its notifications show now."""
    texts = [str(w.render()) for w in app.screen.query("Static")]
    return "\n".join(texts + notifications(app))


def assert_logged_sentence(text: str, crash_log: Path, what: str) -> None:
    assert f"{what}. Details were written to {crash_log}." in " ".join(text.split()), text
    assert RAW not in text and "ValueError" not in text and "Traceback" not in text
    log = crash_log.read_text()
    assert "Traceback (most recent call last)" in log and f"ValueError: {RAW}" in log
    assert "command=tui" in log


def boom(*args, **kwargs):
    raise ValueError(RAW)


async def open_new_session(pilot) -> None:
    await login(pilot)
    await pilot.press("enter")  # DEMO-001
    await pilot.pause()
    await pilot.press("s")
    await pilot.pause()
    assert isinstance(pilot.app.screen, NewSessionScreen)


async def build_and_wait(pilot) -> str:
    app = pilot.app
    await pilot.press("ctrl+s")
    await until(pilot, lambda: not app.screen.building, what="build finished")
    return str(app.screen.query_one("#session-message").render())


@sync
async def test_a_failed_realtime_start_names_the_crash_log(make_app, crash_log, monkeypatch):
    monkeypatch.setattr("fesapp.tui.screens.new_session.build_session", boom)
    app = make_app(realtime=True)  # the rig runs in the real-time process, as in `fesapp --mock`
    async with app.run_test(size=SIZE) as pilot:
        await open_new_session(pilot)
        message = await build_and_wait(pilot)
        assert message.startswith("Not started: ")
        assert_logged_sentence(message, crash_log, "The real-time process could not start")
        assert not app.session_live and app.screen.query_one("#start").disabled is False


@sync
async def test_a_failed_in_process_build_names_the_crash_log(make_app, crash_log, monkeypatch):
    monkeypatch.setattr("fesapp.tui.screens.new_session.build_session", boom)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_new_session(pilot)
        message = await build_and_wait(pilot)
        assert_logged_sentence(message, crash_log, "The session could not be prepared")


@sync
async def test_an_expected_refusal_keeps_its_own_sentence(make_app, crash_log, monkeypatch):
    def refuse(*args, **kwargs):
        raise SessionConfigError(["target angle 200° is outside this patient's window [0, 120]°"])

    monkeypatch.setattr("fesapp.tui.screens.new_session.build_session", refuse)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_new_session(pilot)
        message = await build_and_wait(pilot)
        # the brackets are the message's, shown as text (not taken for markup)
        assert "Target angle 200° is outside this patient's window [0, 120]°" in message
        assert "Details were written" not in message
    assert not crash_log.exists()


@sync
async def test_calibration_rearm_end_and_trial_errors_name_the_crash_log(
    make_app, crash_log, monkeypatch
):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        screen = app.screen
        assert isinstance(screen, LiveSessionScreen)

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(runner, "calibrate", boom)
            await pilot.press("c")
            await until(pilot, lambda: not screen.busy, what="calibration worker done")
            await until(pilot, lambda: any("calibration" in n for n in notifications(app)))
        assert_logged_sentence(shown(app), crash_log, "The calibration failed")

        await calibrate(pilot, runner)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(runner, "run_trial", boom)  # in the runner's own trial thread
            await pilot.press("t")
            await until(pilot, lambda: any("trial failed" in n for n in notifications(app)))
        assert_logged_sentence(shown(app), crash_log, "The trial failed")

        hold = HoldTrial(trial=1)
        runner.fault_plan = hold
        await pilot.press("t")
        await until(pilot, hold.reached.is_set, what="trial 1 stimulating")
        await pilot.press("space")
        await until(pilot, lambda: runner.state is State.SAFE_STOP and not screen.busy)
        runner.fault_plan = None
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(runner, "rearm", boom)
            await pilot.press("r", "y")
            await until(pilot, lambda: any("re-arm failed" in n for n in notifications(app)))
        assert_logged_sentence(shown(app), crash_log, "The re-arm failed")

        real_end, calls = runner.end, []

        def end_once(*args, **kwargs):  # fails once; quitting then ends the session for real
            calls.append(args)
            if len(calls) == 1:
                raise ValueError(RAW)
            return real_end(*args, **kwargs)

        monkeypatch.setattr(runner, "end", end_once)
        await until(pilot, lambda: not screen.busy)
        await pilot.press("e", "y")
        await until(pilot, lambda: any("could not be ended" in n for n in notifications(app)))
        assert_logged_sentence(shown(app), crash_log, "The session could not be ended")
        assert crash_log.read_text().count(f"ValueError: {RAW}") == 4  # one entry per failure


@sync
async def test_an_estop_error_names_the_crash_log(make_app, crash_log, monkeypatch):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        real_estop = runner.estop
        calls = []

        def estop_fails_once(*args, **kwargs):
            calls.append(args)
            if len(calls) == 1:
                raise ValueError(RAW)
            return real_estop(*args, **kwargs)

        monkeypatch.setattr(runner, "estop", estop_fails_once)
        await pilot.press("space")
        await pilot.pause()
        note = next(n for n in notifications(app) if "e-stop" in n)
        assert_logged_sentence(
            note, crash_log, "The e-stop reported an error (the stop frame was attempted)"
        )


@sync
async def test_a_login_that_cannot_read_the_database_names_the_crash_log(
    make_app, seeded, crash_log, monkeypatch
):
    app = make_app()
    monkeypatch.setattr(seeded.store, "authenticate", boom)
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        message = str(app.screen.query_one("#login-message").render())
        assert_logged_sentence(message, crash_log, "The database could not be read")


@pytest.mark.skipif(not REPORTS, reason="fesapp.report is not part of this tree")
@sync
async def test_a_failed_export_names_the_crash_log(make_app, seeded, crash_log, monkeypatch):
    recorded_session(seeded)
    monkeypatch.setattr("fesapp.report.export_session", boom)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "h")
        await pilot.pause()
        await pilot.press("x")
        await pilot.pause()
        await pilot.press("ctrl+s")
        await app.workers.wait_for_complete()
        await pilot.pause()
        message = str(app.screen.query_one("#export-message").render())
        assert_logged_sentence(message, crash_log, "The export failed")


@sync
async def test_a_failed_progress_export_names_the_crash_log(
    make_app, seeded, crash_log, monkeypatch
):
    recorded_session(seeded)
    monkeypatch.setattr("fesapp.tui.screens.progress.export_patient", boom)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "g")
        await pilot.pause()
        await pilot.press("x")
        await pilot.pause()
        await pilot.press("ctrl+s")
        await app.workers.wait_for_complete()
        await pilot.pause()
        message = str(app.screen.query_one("#progress-export-message").render())
        assert_logged_sentence(message, crash_log, "The export failed")


def test_a_connection_probe_shows_a_port_error_and_logs_a_bug(crash_log, monkeypatch):
    from fesapp.tui import connection

    class Broken:
        def __init__(self, url: str, *clock: object) -> None:
            raise OSError(2, "No such file or directory", url)

    monkeypatch.setattr("drivers.rehastim2.RehaStim2", Broken)
    ok, text = connection._probe_stimulator("/dev/ttyUSB9")
    assert not ok and "No such file or directory" in text and "/dev/ttyUSB9" in text
    assert not crash_log.exists()  # a port's own error is the finding, not a bug

    monkeypatch.setattr("drivers.rehastim2.RehaStim2", boom)
    ok, text = connection._probe_stimulator("/dev/ttyUSB9")
    assert not ok
    assert_logged_sentence(text, crash_log, "The stimulator test failed")


@sync
async def test_a_crash_of_the_app_is_logged_not_printed(make_app, crash_log):
    app = make_app()

    def broken_handler() -> None:
        raise ValueError(RAW)

    with pytest.raises(ValueError):
        async with app.run_test(size=SIZE) as pilot:
            await login(pilot)
            app.call_later(broken_handler)
            await pilot.pause(0.2)
    error, log = app.crash
    assert isinstance(error, ValueError) and log == crash_log
    assert f"ValueError: {RAW}" in crash_log.read_text()
    assert app._exit_renderables == []  # no traceback (with locals) on the terminal


def test_a_crashed_ui_exits_70_with_one_line(tmp_path, monkeypatch, capsys):
    from fesapp.cli import main

    log = tmp_path / "logs" / LOG_NAME
    monkeypatch.setenv("FESAPP_DB", f"sqlite:///{tmp_path / 'clinic.db'}")
    monkeypatch.setattr("fesapp.tui.app.run_tui", lambda store, **options: (ValueError(RAW), log))
    assert main([]) == 70
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"fesapp: internal error: the terminal UI stopped (ValueError); details written to {log}"
    ]
