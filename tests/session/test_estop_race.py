"""Issue 12.1: after an e-stop nothing may send a stimulation update.

On the RehaStim2 every update is a StartChannelListMode frame (vendor protocol v1.24, "Channel
List Mode": the Start command carries the pulse parameters and is repeated for each change), and
StopChannelListMode ends stimulation. So on the wire, within a trial, no Start may follow the
first Stop. The emulator's record is the wire as the device saw it.
"""

import numpy as np

from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.state import State
from protocols import sciencemode2 as sm2

STOP = sm2.Command.STOP_CHANNEL_LIST_MODE
START = sm2.Command.START_CHANNEL_LIST_MODE


def _starts_after_first_stop(emulator, since: float) -> list:
    rx = [e for e in emulator.received() if e.time >= since]
    first_stop = next((i for i, e in enumerate(rx) if e.command == STOP), None)
    assert first_stop is not None, "no StopChannelListMode on the wire"
    return [e for e in rx[first_stop:] if e.command == START]


class _StopInsideSample:
    """A fault plan whose e-stop arrives while the loop is computing sample `at` (between the
    stop check at the top of the sample and the update at its end), as a therapist's press on
    another thread can."""

    def __init__(self, at: int) -> None:
        self.at = at

    def prepare(self, trial, rig, loop, stepper):
        outer = self

        class Stepper:
            def input(self, t):
                u = stepper.input(t)
                if t == outer.at:
                    loop.request_stop("estop", "pressed inside the sample")
                return u

            def update(self, t, u, y):
                stepper.update(t, u, y)

        return Stepper()


def test_estop_inside_a_sample_is_not_followed_by_that_samples_update(make_runner):
    runner = make_runner()
    runner.calibrate()
    runner.confirm_map("the test", "the configured map, no ramp")
    runner.fault_plan = _StopInsideSample(at=120)
    emulator = runner.rig.emulator
    summary = runner.run_trial()
    assert summary.status == "aborted" and summary.abort_kind == "estop"
    assert emulator.received(START), "the trial stimulated before the e-stop"
    assert _starts_after_first_stop(emulator, summary.result.started_at) == []
    assert not emulator.stimulating and runner.state is State.SAFE_STOP


def test_injected_estop_at_the_top_of_a_sample_sends_no_update_after_stop(make_runner):
    runner = make_runner()
    runner.calibrate()
    runner.confirm_map("the test", "the configured map, no ramp")
    runner.fault_plan = FaultPlan([FaultSpec("estop", 1, 1.5)], runner.settings.period_s)
    emulator = runner.rig.emulator
    summary = runner.run_trial()
    assert summary.abort_kind == "estop"
    assert _starts_after_first_stop(emulator, summary.result.started_at) == []
    # and the stored trial ends at the sample of the e-stop, not one later
    assert summary.samples == 150


def test_driver_checks_the_stop_flag_under_the_lock_that_writes_frames(make_runner):
    """update_unless: the flag is read while the driver's send lock is held (the lock under
    which emergency_stop disarms and writes the stop frame), so a stop requested before that
    point always wins."""
    runner = make_runner()
    stim, emulator = runner.rig.stimulator, runner.rig.emulator
    seen = []

    def stopped() -> bool:
        seen.append(stim._send_lock._is_owned())
        return True

    before = len(emulator.received(START))
    stimulation = runner.map.stimulation(np.array([100]))
    assert stim.update_unless(stimulation, stopped) is False
    assert seen == [True] and len(emulator.received(START)) == before
    assert stim.update_unless(stimulation, lambda: False) is True
    assert len(emulator.received(START)) == before + 1
    stim.stop()
