"""Pilot tests of the live session: trials from the keyboard, e-stop, exit and crash safety."""

from __future__ import annotations

import threading

import pytest

from fesapp.session.state import State
from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.screens.live import LiveSessionScreen
from protocols.sciencemode2 import Command
from tests.tui.conftest import login, sync, until

SIZE = (120, 45)
STOP = Command.STOP_CHANNEL_LIST_MODE


async def open_live_session(pilot):
    """Log in, open DEMO-001, build a mock session with the form's defaults."""
    app = pilot.app
    await login(pilot)
    await pilot.press("enter")  # DEMO-001
    await pilot.pause()
    await pilot.press("s")  # new session
    await pilot.pause()
    await pilot.press("ctrl+s")  # build it
    await until(pilot, lambda: isinstance(app.screen, LiveSessionScreen), what="live screen")
    await pilot.pause()
    return app.runner


async def calibrate(pilot, runner):
    """C: the voluntary trial 0 and then the stimulation ramp, until T works."""
    await pilot.press("c")
    screen = pilot.app.screen
    await until(
        pilot,
        lambda: runner.state is State.READY and not screen.busy and screen.ramp_done,
        what="calibrated (voluntary trial and ramp)",
    )
    await pilot.pause()


class HoldTrial:
    """Fault plan that holds one trial at a sample (stimulating) until it is stopped."""

    def __init__(self, trial: int, sample: int = 60) -> None:
        self.trial, self.sample = trial, sample
        self.reached = threading.Event()

    def prepare(self, trial, rig, loop, stepper):
        if trial == self.trial:

            def hold(t: int) -> None:
                if t == self.sample:
                    self.reached.set()
                    loop._stop.wait(10.0)  # until the e-stop (the loop's own stop request)

            loop.fault_injector = hold
        return stepper


@sync
async def test_three_trials_from_the_keyboard(make_app, seeded, monkeypatch):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        assert runner.state is State.SETUP
        await pilot.press("t")  # not calibrated yet: the trial key does nothing
        await pilot.pause()
        assert runner.state is State.SETUP and not runner.trials
        await calibrate(pilot, runner)
        monkeypatch.setattr(LiveSessionScreen, "REPEAT_GUARD_S", 60.0)
        await pilot.press("t", "t")  # READY just began: a held key repeating, not a decision
        await pilot.pause()
        assert len(runner.trials) == 1 and runner.state is State.READY
        monkeypatch.setattr(LiveSessionScreen, "REPEAT_GUARD_S", 0.0)
        for n in (2, 3, 4):
            await pilot.press("t")
            await until(pilot, lambda n=n: runner.state is State.READY and len(runner.trials) == n)
        await pilot.pause(0.2)
        screen = app.screen
        assert [t.index for t in runner.trials] == [0, 1, 2, 3]
        assert all(t.status == "complete" for t in runner.trials)
        assert screen.query_one("#trials").row_count == 4
        assert screen.query_one("#residuals").row_count == 5
        assert "Selected model" in str(screen.query_one("#model").render())
        assert "READY" in str(screen.query_one("#banner").render())
        session_id = runner.recorder.session_id
        await pilot.press("e")
        await pilot.press("y")
        await until(pilot, lambda: app.runner is None, what="session end")
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert repo.get_session(session_id).status == "completed"
        assert [t.trial_index for t in repo.list_trials(session_id)] == [0, 1, 2, 3]


@sync
async def test_estop_keys_during_a_trial_stop_stimulation(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        await calibrate(pilot, runner)
        hold = HoldTrial(trial=1)
        runner.fault_plan = hold
        emulator = runner.rig.emulator
        await pilot.press("t")
        await until(pilot, hold.reached.is_set, what="trial 1 stimulating")
        await pilot.pause()
        assert runner.state is State.TRIAL
        assert "STIMULATING" in str(app.screen.query_one("#banner").render())
        stops_before = len(emulator.received(STOP))
        await pilot.press("space")
        assert len(emulator.received(STOP)) > stops_before  # on the wire at once
        await until(pilot, lambda: len(runner.trials) == 2, what="aborted trial stored")
        await pilot.pause(0.2)
        assert runner.state is State.SAFE_STOP
        assert runner.trials[-1].status == "aborted" and runner.trials[-1].abort_kind == "estop"
        assert "SAFE STOP" in str(app.screen.query_one("#banner").render())
        await pilot.press("t")  # no trial from safe stop
        await pilot.pause()
        assert runner.state is State.SAFE_STOP and len(runner.trials) == 2
        await pilot.press("r")  # re-arm asks first; N keeps the safe stop
        await pilot.press("n")
        await pilot.pause()
        assert runner.state is State.SAFE_STOP
        await pilot.press("r")
        await pilot.press("y")
        await until(pilot, lambda: runner.state is State.READY, what="re-armed")
        runner.fault_plan = None
        await pilot.press("t")
        await until(pilot, lambda: len(runner.trials) == 3 and runner.state is State.READY)
        # Escape is the e-stop too
        hold = HoldTrial(trial=3)
        runner.fault_plan = hold
        await pilot.press("t")
        await until(pilot, hold.reached.is_set, what="trial 3 stimulating")
        stops_before = len(emulator.received(STOP))
        await pilot.press("escape")
        assert len(emulator.received(STOP)) > stops_before
        await until(pilot, lambda: len(runner.trials) == 4, what="second aborted trial stored")
        assert runner.state is State.SAFE_STOP
    with seeded.store.unit_of_work(seeded.admin) as repo:
        trials = repo.list_trials(runner.recorder.session_id)
        assert [t.status for t in trials] == ["complete", "aborted", "complete", "aborted"]


@sync
async def test_leaving_the_app_during_a_trial_makes_the_rig_safe(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        await calibrate(pilot, runner)
        emulator = runner.rig.emulator
        # While the quit question is open, Space is still the e-stop; N stays in the app.
        hold = HoldTrial(trial=1)
        runner.fault_plan = hold
        await pilot.press("t")
        await until(pilot, hold.reached.is_set, what="trial 1 stimulating")
        await pilot.press("ctrl+q")
        assert isinstance(app.screen, ConfirmScreen)
        stops_before = len(emulator.received(STOP))
        await pilot.press("space")
        assert len(emulator.received(STOP)) > stops_before
        await until(pilot, lambda: len(runner.trials) == 2, what="aborted trial stored")
        await pilot.press("n")
        await pilot.press("r", "y")
        await until(pilot, lambda: runner.state is State.READY, what="re-armed")
        # Quitting for real during a trial: the rig is made safe on the way out.
        hold = HoldTrial(trial=2)
        runner.fault_plan = hold
        await pilot.press("t")
        await until(pilot, hold.reached.is_set, what="trial 2 stimulating")
        stops_before = len(emulator.received(STOP))
        await pilot.press("ctrl+q")  # quitting asks while a session runs
        await pilot.press("y")
        await pilot.pause()
    assert len(emulator.received(STOP)) > stops_before
    assert runner.state in (State.SAFE_STOP, State.ENDED)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        session = repo.get_session(runner.recorder.session_id)
        assert session.status == "aborted"
        statuses = [t.status for t in repo.list_trials(session.id)]
        assert statuses == ["complete", "aborted", "aborted"]


@sync
async def test_a_crash_in_the_ui_during_a_trial_makes_the_rig_safe(make_app):
    app = make_app()
    with pytest.raises(ZeroDivisionError):
        async with app.run_test(size=SIZE) as pilot:
            runner = await open_live_session(pilot)
            await calibrate(pilot, runner)
            hold = HoldTrial(trial=1)
            runner.fault_plan = hold
            stops_before = len(runner.rig.emulator.received(STOP))
            await pilot.press("t")
            await until(pilot, hold.reached.is_set, what="trial 1 stimulating")

            def broken_handler() -> None:
                raise ZeroDivisionError("a bug in a screen")

            app.call_later(broken_handler)
            await pilot.pause(0.2)
    assert len(runner.rig.emulator.received(STOP)) > stops_before
    assert runner.state in (State.SAFE_STOP, State.ENDED)
