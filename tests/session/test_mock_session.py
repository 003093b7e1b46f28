"""Whole sessions through the mock devices: real drivers, real wire protocols, virtual arm."""

import numpy as np
import pytest

from fesapp.session.faults import KINDS, FaultPlan, FaultSpec
from fesapp.session.state import State, TransitionError
from protocols import sciencemode2 as sm2

STOP = sm2.Command.STOP_CHANNEL_LIST_MODE
START = sm2.Command.START_CHANNEL_LIST_MODE


def test_ten_trial_session_learns_and_is_stored(make_runner, demo):
    store, actor, _ = demo
    runner = make_runner()
    voluntary = runner.calibrate()
    assert voluntary.status == "complete" and voluntary.result.pulse_us.max() == 0
    runner.confirm_map("test", "the configured map (the virtual muscle's own)")
    for _ in range(10):
        assert runner.run_trial().status == "complete"
    runner.end()
    errors = [t.error_intent for t in runner.trials]
    assert errors[-1] < 0.15 * errors[0]  # well below the voluntary-only error
    assert np.mean(errors[-3:]) < 0.25 * errors[0]
    with store.unit_of_work(actor) as repo:
        session = repo.load_session(runner.recorder.session_id)
        assert session.status == "completed" and len(session.candidates) == 800
        trials = repo.list_trials(session.id)
        assert [t.trial_index for t in trials] == list(range(11))
        assert all(t.status == "complete" and t.n_samples == 400 for t in trials)
        last = trials[-1]
        np.testing.assert_allclose(last.signal("angle"), runner.trials[-1].result.angle)
        assert last.residual.array().shape == (800,)
        assert last.selected_candidate == runner.trials[-1].update.index
        assert session.config["modes"]["mode"] == "clinical" and session.config["Q"] == 10.0


@pytest.mark.parametrize("kind", KINDS)
def test_each_fault_stops_within_a_period_is_stored_and_needs_rearm(kind, make_runner, demo):
    store, actor, _ = demo
    runner = make_runner()
    runner.fault_plan = FaultPlan([FaultSpec(kind, 1, 1.5)], runner.settings.period_s)
    runner.calibrate()
    runner.confirm_map("test")
    emulator = runner.rig.emulator
    summary = runner.run_trial()
    res = summary.result
    assert summary.status == "aborted", summary
    assert 140 <= summary.samples <= 160  # the samples up to the fault, not more
    period = runner.settings.period_s
    if kind == "serial-disconnect":
        # The link is dead: no frame can reach the device; its watchdog stops it in 1.2 s.
        assert summary.abort_kind == "serial-disconnect"
        t_fault = res.fault_at
        runner.rig.clock.advance(1.3)
        emulator.poll(runner.rig.clock.now())
        assert not emulator.stimulating and emulator.watchdog_expiries == 1
        assert t_fault is not None
    else:
        stops = [e for e in emulator.received(STOP) if e.time >= res.started_at]
        assert stops, "no StopChannelListMode on the wire"
        assert stops[0].time - res.fault_at <= period + 1e-9
        assert not emulator.stimulating
    expected = {"sensor-dropout": "sensor-timeout", "estop": "estop"}.get(kind, kind)
    assert summary.abort_kind == expected
    assert runner.state is State.SAFE_STOP
    with pytest.raises(TransitionError):
        runner.run_trial()
    with store.unit_of_work(actor) as repo:
        trials = repo.list_trials(runner.recorder.session_id)
        aborted = trials[-1]
        assert aborted.status == "aborted" and aborted.n_samples == summary.samples
        assert aborted.abort_reason.startswith(expected)
        events = repo.list_events(runner.recorder.session_id)
        assert any(e.kind in ("fault", "estop") and e.trial_index == 1 for e in events)
    if kind != "serial-disconnect":
        runner.rearm()
        assert runner.run_trial().status == "complete"


def test_device_watchdog_stops_stimulation_when_the_loop_freezes(make_runner):
    runner = make_runner()
    runner.calibrate()
    runner.confirm_map("test")
    emulator = runner.rig.emulator
    runner.fault_plan = FaultPlan([FaultSpec.parse("loop-freeze@1:1.0")], 0.01)
    summary = runner.run_trial()
    assert emulator.watchdog_expiries == 1 and not emulator.stimulating
    assert any("watchdog" in note for note in emulator.events())
    # after the freeze the driver finds the device reset and the trial ends in safe stop
    assert summary.status == "aborted" and runner.state is State.SAFE_STOP
    runner.rearm()
    assert runner.run_trial().status == "complete"


def test_limits_hold_on_the_wire_whatever_the_controller_asks(make_runner, demo):
    store, actor, patient_id = demo
    from fesapp.store import ChannelLimit

    with store.unit_of_work(actor) as repo:
        current = repo.current_limits(patient_id)
        from fesapp.store import limits_of

        lim = limits_of(current)
        from dataclasses import replace

        repo.set_limits(patient_id, replace(lim, channels=(ChannelLimit(1, 40, 150),)))
    runner = make_runner(gain_us=400.0)  # a map 5x too steep: the controller asks far too much
    runner.calibrate()
    runner.confirm_map("test")
    for _ in range(3):
        if runner.state is State.SAFE_STOP:
            runner.rearm()
        runner.run_trial()
    starts = runner.rig.emulator.received(START)
    assert starts, "stimulation was sent"
    widths = [p.pulse_width_us for e in starts for p in e.message.pulses]
    currents = [p.current_mA for e in starts for p in e.message.pulses]
    assert max(widths) <= 150 and max(currents) <= 40
    assert any(c.kind == "pulse_limit" for t in runner.trials for c in t.result.clips)


def test_stimulation_ramp_finds_threshold_and_gain_within_limits(make_runner):
    # The virtual muscle: threshold 1800 nC (60 us at 30 mA), 80 us per unit of input.
    runner = make_runner(threshold_us=150.0, gain_us=40.0)  # a poor starting map
    runner.calibrate()
    ramp = runner.calibrate_ramp()
    assert runner.state is State.READY and ramp.target_us is not None
    assert 50 <= ramp.threshold_us <= 80 and 70 <= ramp.gain_us <= 95
    assert 60 <= ramp.motor_threshold_us <= 90
    assert runner.map.channels[0].gain_us == ramp.gain_us
    starts = runner.rig.emulator.received(START)
    assert max(p.pulse_width_us for e in starts for p in e.message.pulses) <= 400
    assert runner.run_trial().status == "complete"


def test_estop_during_the_ramp_stops_at_once(make_runner):
    runner = make_runner()
    runner.calibrate()
    runner.fault_plan = None
    emulator = runner.rig.emulator
    import threading

    # e-stop from another thread while the ramp runs (simulated time: wait for stimulation)
    def press():
        import time

        deadline = time.monotonic() + 20
        while not emulator.stimulating and time.monotonic() < deadline:
            time.sleep(0.0002)
        runner.estop("therapist pressed e-stop")

    t = threading.Thread(target=press)
    t.start()
    runner.calibrate_ramp()
    t.join()
    assert runner.state is State.SAFE_STOP and not emulator.stimulating
    assert emulator.received(STOP)


def test_mock_sessions_store_the_intended_movement_and_reports_plot_it(make_runner, demo, tmp_path):
    store, actor, _ = demo
    runner = make_runner()
    runner.calibrate()
    runner.confirm_map("test")
    runner.run_trial()
    with store.unit_of_work(actor) as repo:
        trial = repo.list_trials(runner.recorder.session_id)[-1]
        intention = trial.signal("intention")
    np.testing.assert_allclose(intention, runner.intention(2))
    from fesapp.report import load_report

    report = load_report(store, actor, runner.recorder.session_id)
    assert report.intention_recorded


def test_a_gross_request_stops_the_trial_on_the_wire_for_a_400_us_limit(make_runner, demo):
    """Issue 12.2: with a map gain 50x too steep and a 400 us limit the trial stops on the
    gross-request rule, not after 51 samples at the limit (sustained clipping)."""
    store, actor, patient_id = demo
    from dataclasses import replace

    from fesapp.store import ChannelLimit, limits_of

    with store.unit_of_work(actor) as repo:
        lim = limits_of(repo.current_limits(patient_id))
        repo.set_limits(
            patient_id,
            replace(lim, channels=(ChannelLimit(1, 40, 400),), max_pulse_width_step_us=500),
        )
    runner = make_runner(gain_us=4000.0)
    runner.calibrate()
    runner.confirm_map("test", "a deliberately wrong map")
    summary = runner.run_trial()
    assert summary.status == "aborted" and summary.abort_kind == "limit-violation"
    assert "in a row" not in summary.abort_detail  # the gross rule, not sustained clipping
    assert int((summary.result.pulse_us >= 400).sum()) < 20  # not 51 samples at the limit
