"""A whole session against the RehaStim2 emulator with the vendor's answer latency on (2.3):
faults in the middle, automatic re-arms, and the Figure 4 trial cycle on the wire."""

import itertools

from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.state import State
from protocols import sciencemode2 as sm2

C = sm2.Command


def test_session_with_estop_and_stimulation_error_rearms_cleanly(make_runner):
    runner = make_runner()
    emulator = runner.rig.emulator
    assert emulator.latency.typical_max_s == 0.024  # the default: vendor latency on
    runner.fault_plan = FaultPlan(
        [FaultSpec("estop", 1, 1.0), FaultSpec("stim-error", 3, 1.5)], runner.settings.period_s
    )
    runner.calibrate()
    runner.confirm_map("the test", "the configured map, no ramp")
    statuses = []
    for _ in range(5):
        if runner.state is State.SAFE_STOP:
            runner.rearm(who="test")
        statuses.append(runner.run_trial().status)
    runner.end()
    # trials 1..5: the e-stopped trial 1 and the faulted trial 3 aborted, every other complete
    assert statuses == ["aborted", "complete", "aborted", "complete", "complete"]
    assert [t.abort_kind for t in runner.trials if t.status == "aborted"] == [
        "estop",
        "stim-error",
    ]
    assert emulator.answers(sm2.Result.WRONG_MODE) == []  # Figure 4 respected throughout
    assert emulator.watchdog_expiries == 0
    assert all(a.message.ok for a in emulator.answers())
    # every stimulated trial starts from start mode with InitChannelListMode (Figure 4)
    cmds = [e.command for e in emulator.received() if e.command != C.GET_STIMULATION_MODE]
    for i, cmd in enumerate(cmds):
        if cmd == C.START_CHANNEL_LIST_MODE and cmds[i - 1] != C.START_CHANNEL_LIST_MODE:
            assert cmds[i - 1] == C.INIT_CHANNEL_LIST_MODE
    # after the e-stop, only stop frames and keep-alives until the re-arm initialises again
    estopped = next(t for t in runner.trials if t.abort_kind == "estop").result
    received = emulator.received()
    t_estop = estopped.fault_at - 0.02
    first = next(i for i, e in enumerate(received)
                 if e.command == C.STOP_CHANNEL_LIST_MODE and e.time >= t_estop)  # fmt: skip
    until = next(i for i in range(first, len(received))
                 if received[i].command == C.INIT_CHANNEL_LIST_MODE)  # fmt: skip
    between = {e.command for e in received[first:until]}
    assert between <= {C.STOP_CHANNEL_LIST_MODE, C.GET_STIMULATION_MODE}, between
    starts = [e.time for e in emulator.received(C.START_CHANNEL_LIST_MODE)]
    t1 = 1 / runner.rig.stimulator.frequency_hz
    assert min(b - a for a, b in itertools.pairwise(starts)) >= t1 - 1e-9


def test_learning_uses_the_pulse_width_the_device_acknowledged(make_runner):
    runner = make_runner()
    runner.calibrate()
    runner.confirm_map("the test", "the configured map, no ramp")
    summary = runner.run_trial()
    assert summary.status == "complete"
    res = summary.result
    # the applied input lags the sent pulse width: the device's answer comes 10-100 ms later
    first_sent = int((res.pulse_us[:, 0] > 0).argmax())
    first_applied = int((res.u_applied[:, 0] > 0).argmax())
    assert first_applied > first_sent
