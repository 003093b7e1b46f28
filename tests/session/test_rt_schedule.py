"""The real-time loop's wake-up and its threads' priorities: logic only, no timing asserts."""

import os

import numpy as np
import pytest

from fesapp.session.realtime import priority as rt_priority
from fesapp.session.realtime import probe as rt_probe
from fesapp.session.trial import schedule
from fesapp.session.trial.schedule import SPIN_S, PeriodicSchedule


class SteppingClock:
    """A real-clock stand-in: a sleep moves it by the time slept, each reading by 10 us."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        self.t += 1e-5
        return self.t


def test_the_wake_up_sleeps_once_then_spins_without_releasing_the_gil(monkeypatch):
    clock = SteppingClock()
    sleeps: list[tuple[float, float]] = []  # (when, how long)

    def sleep(s: float) -> None:
        sleeps.append((clock.t, s))
        clock.t += s

    monkeypatch.setattr(schedule.time, "sleep", sleep)
    sched = PeriodicSchedule(clock, 0.01)
    woke = [sched.wait_next() for _ in range(3)]
    # one sleep per period, ending SPIN_S before the deadline; never sleep(0), which would
    # hand the interpreter lock to another thread just before the deadline
    assert len(sleeps) == 3
    for k, (w, (at, s)) in enumerate(zip(woke, sleeps, strict=True), start=1):
        assert s > 0 and at + s == pytest.approx(sched.deadline(k) - SPIN_S)
        assert sched.deadline(k) <= w < sched.deadline(k) + 1e-4  # the spin ends at it
    assert SPIN_S < 0.0005  # below the real-time process's GIL switch interval


def test_a_wake_up_already_late_does_not_sleep(monkeypatch):
    clock = SteppingClock()
    monkeypatch.setattr(schedule.time, "sleep", lambda s: pytest.fail(f"slept {s}"))
    sched = PeriodicSchedule(clock, 0.01)
    clock.t = 0.0099  # within SPIN_S of the deadline: spin only
    assert sched.wait_next() >= 0.01


def _fake_sched(monkeypatch, levels):
    calls = {}
    monkeypatch.setattr(rt_priority.os, "sched_getscheduler", lambda tid: levels[tid][0])
    monkeypatch.setattr(
        rt_priority.os, "sched_getparam", lambda tid: os.sched_param(levels[tid][1])
    )

    def setsched(tid, policy, param):
        if tid == 4:
            raise ProcessLookupError(3, "No such process")  # ended meanwhile
        calls[tid] = (policy, param.sched_priority)

    monkeypatch.setattr(rt_priority.os, "sched_setscheduler", setsched)
    return calls


def test_every_python_thread_runs_just_below_the_loop(monkeypatch):
    fifo = os.SCHED_FIFO
    # 1 the loop, 2 the listener, 3 a device thread at the old base level, 4 one that ended,
    # 5 a keep-alive started by a device call at the loop's level
    levels = {1: (fifo, 60), 2: (fifo, 60), 3: (fifo, 50), 4: (fifo, 50), 5: (fifo, 60)}
    calls = _fake_sched(monkeypatch, levels)
    grant = {"policy": "SCHED_FIFO", "priority": 50, "loop_priority": 60}
    placed = rt_priority.place_threads(grant, top={1, 2}, python_threads=[1, 2, 3, 4, 5])
    assert calls == {3: (fifo, 59), 5: (fifo, 59)} and placed == {3: 59, 5: 59}
    assert grant["helper_priority"] == 60 - rt_priority.HELPER_BELOW


def test_no_real_time_grant_places_nothing(monkeypatch):
    calls = _fake_sched(monkeypatch, {1: (0, 0)})
    grant = rt_priority.not_asked()
    assert rt_priority.place_threads(grant, top={1}, python_threads=[1, 2]) == {}
    assert calls == {}


def _probe_with(rows):
    """A probe whose table holds `rows` (dicts of column: value) as if a trial ran."""
    probe = rt_probe.LoopProbe(len(rows))
    probe.close()
    for t, row in enumerate(rows):
        for col, v in row.items():
            probe.table[t, col] = v
    probe.t = len(rows) - 1
    return probe


def _sample(start, wait0, woke, **extra):
    P = rt_probe
    row = {P.READ0: start, P.READ1: start + 1e-4, P.WAIT0: wait0, P.WOKE: woke}
    row[P.TARGET] = extra.pop("target", start + 0.01)
    row.update({getattr(P, k): v for k, v in extra.items()})
    return row


def test_the_probe_names_the_late_phase_of_each_long_period():
    rows = [_sample(0.00, 0.0005, 0.0100, RUNS_WOKE=1)]
    # sample 1 woke 8 ms late, runnable all that time: another thread had the CPU
    rows.append(_sample(0.01, 0.0105, 0.0280, target=0.02, RQ_WOKE=0.0079, RUNS_WOKE=2))
    # sample 2's control step ran 12 ms, past the next deadline
    rows.append(_sample(0.028, 0.040, 0.040, target=0.030, CPU_WAIT=0.012))
    rows.append(_sample(0.045, 0.0455, 0.05))
    found = _probe_with(rows).explain(trial=3)
    assert [(p["sample"], p["late_phase"]) for p in found] == [(1, "wake-up"), (2, "control_step")]
    assert found[0]["cause"].startswith("runnable but not running")
    assert found[0]["late_by_ms"] == pytest.approx(8.0)
    assert found[1]["cause"].startswith("running")
    assert rt_probe.summarize(found)["by_late_phase"] == {"wake-up": 1, "control_step": 1}


def test_a_late_timer_is_told_apart_from_a_gil_wait():
    # blocked 6 ms beyond the planned sleep: put on a CPU once (the timer) or twice (then GIL)
    for runs, cause in ((1, "timer woke the thread late"), (2, "blocked: waiting for the")):
        rows = [
            _sample(0.0, 0.0005, 0.01),
            _sample(0.01, 0.0105, 0.026, target=0.02, RUNS_WOKE=runs),
            _sample(0.026, 0.0265, 0.03),
        ]
        (found,) = _probe_with(rows).explain(trial=1)
        assert found["cause"].startswith(cause), found


def test_the_thread_census_names_this_thread_and_its_policy():
    census = rt_probe.thread_census()
    me = [c for c in census if c["name"] == "MainThread"]
    assert me and me[0]["policy"] in rt_probe.POLICIES.values()
    assert np.isfinite(me[0]["cpu_s"])


def test_a_stall_after_an_on_time_wake_up_is_not_blamed_on_the_wake_up():
    rows = [
        _sample(0.0, 0.0005, 0.01),
        _sample(0.01, 0.0105, 0.02, target=0.02),  # on time, then 8 ms before the next read
        _sample(0.028, 0.0285, 0.03, target=0.03),
        _sample(0.03, 0.0305, 0.04, target=0.04),
    ]
    (found,) = _probe_with(rows).explain(trial=1)
    assert found["late_phase"].startswith("after wake-up")
    assert found["late_by_ms"] == pytest.approx(8.0, abs=0.01)


def test_steal_during_the_wait_is_named_as_the_host():
    rows = [
        _sample(0.0, 0.0005, 0.01),
        _sample(0.01, 0.0105, 0.027, target=0.02, RUNS_WOKE=1, STEAL_WOKE=0.01),
        _sample(0.027, 0.0275, 0.03),
    ]
    (found,) = _probe_with(rows).explain(trial=1)
    assert found["cause"].startswith("the host took the virtual CPU")


def test_the_listener_sleeps_until_the_heartbeat_is_due_not_on_a_short_poll(monkeypatch):
    """It wakes when the application's silence would be overdue, or after BEAT_POLL_S to
    publish its own sign of life for the application's guard (issue 22), whichever is first;
    never on the short poll unless the heartbeat is already overdue."""
    from fesapp.session.realtime import worker as rt_worker
    from fesapp.session.realtime.protocol import HEARTBEAT_TIMEOUT_S, LISTEN_POLL_S

    beat = rt_worker.BEAT_POLL_S
    assert LISTEN_POLL_S < beat < HEARTBEAT_TIMEOUT_S
    worker = rt_worker.Worker(None, bytearray(8 * 64), None)
    monkeypatch.setattr(rt_worker.time, "monotonic", lambda: 100.0)
    worker._last_heard = 100.0 - 0.1  # heard 0.1 s ago: the sign of life is due first
    assert worker._listen_timeout() == pytest.approx(beat)
    due = HEARTBEAT_TIMEOUT_S - beat / 2  # silence overdue in half a beat: wake then
    worker._last_heard = 100.0 - due
    assert worker._listen_timeout() == pytest.approx(HEARTBEAT_TIMEOUT_S - due)
    worker._last_heard = 100.0 - 2 * HEARTBEAT_TIMEOUT_S  # overdue: look again soon
    assert worker._listen_timeout() == LISTEN_POLL_S
    worker._silence_reported = True  # reported once: only the sign of life to keep
    assert worker._listen_timeout() == beat


def test_the_probe_times_each_joint_sensor_and_gives_every_trial_s_phases():
    """A sensor made of parts (drivers.joints.JointSensors) has each part's read timed, with the
    loop thread's blocked time in it (a sleep is blocked time); the rig's sensor gets its own
    parts back at close."""
    import time
    from types import SimpleNamespace

    from drivers.base import AngleSample
    from drivers.joints import JointSensors

    class Part:
        def __init__(self, pause_s: float) -> None:
            self.pause_s = pause_s

        def start(self, period_s: float) -> None:
            pass

        def latest(self) -> AngleSample:
            time.sleep(self.pause_s)
            return AngleSample(0.1, time.monotonic())

    parts = (Part(0.0), Part(0.003))
    joints = JointSensors(("elbow", "wrist"), parts)
    sched = SimpleNamespace(next_sample=lambda: (0, time.monotonic()), deadline=lambda: 0.0)
    loop = SimpleNamespace(sensor=joints, stim=SimpleNamespace(), schedule=sched)
    probe = rt_probe.LoopProbe(5)
    probe.install(loop)
    for _ in range(5):
        assert loop.sensor.latest().angles_rad == (0.1, 0.1)
        loop.schedule.next_sample()
    probe.close()
    assert joints.sensors == parts  # the rig's sensor as it was
    figures = probe.phase_figures(trial=2)
    assert figures["trial"] == 2 and figures["samples"] == 5
    elbow, wrist = (figures["sensor_parts"][j] for j in ("elbow", "wrist"))
    assert wrist["read_ms"]["p50"] >= 3.0 and wrist["blocked_ms"]["p50"] >= 1.5
    assert elbow["read_ms"]["p50"] < wrist["read_ms"]["p50"]
    assert figures["sensor_read_ms"]["p50"] >= wrist["read_ms"]["p50"]
    assert figures["stimulator_send_ms"]["n"] == 0  # nothing was sent
    assert figures["sensor_reads_over_a_period"] == 0
