"""The real-time process (issue 11): heartbeat, e-stop across the boundary, a hung application,
and every fault kind end to end on the real clock through the process.

The emulated RehaStim2 lives in the mock world, the devices' own process, reached by the real
serial driver of the real-time process over a pty (the encoder over slcan); its record of
received frames is the wire, so every fault kind below crosses both process boundaries. On the
RehaStim2 each stimulation update is a StartChannelListMode frame and StopChannelListMode ends
stimulation (vendor protocol v1.24, "Channel List Mode").

On a loaded machine a trial can abort for `sensor-timeout` when the loop does not get its 10 ms
periods; such a trial is retried and reported (`rt_retry`), every other outcome is asserted.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fesapp.session.faults import KINDS, FaultPlan, FaultSpec
from fesapp.session.realtime.client import RemoteRig
from fesapp.session.realtime.protocol import HEARTBEAT_S, HEARTBEAT_TIMEOUT_S, Stimulating, Wire
from fesapp.session.state import State
from protocols import sciencemode2 as sm2
from tests.session.pty_device import EmulatorProcess
from tests.session.rt_retry import (
    calibrated,
    is_timing_abort,
    rearm,
    stimulating,
    with_retry,
)

pytestmark = pytest.mark.rt  # real clock: starts the real-time process

STOP = int(sm2.Command.STOP_CHANNEL_LIST_MODE)
START = int(sm2.Command.START_CHANNEL_LIST_MODE)
PERIOD = 0.01
FAULT_AT_S = 1.5


@pytest.fixture
def rt_runner(make_runner):
    runner = make_runner(realtime=True)
    assert isinstance(runner.rig, RemoteRig), "real-time sessions run in the process"
    return runner


def _no_start_after_first_stop(frames, since: float) -> float:
    frames = [f for f in frames if f[0] >= since]
    stop_at = next(i for i, f in enumerate(frames) if f[1] == STOP)
    assert [f for f in frames[stop_at:] if f[1] == START] == []
    return frames[stop_at][0]


def test_real_time_session_records_what_the_os_granted(rt_runner, demo):
    store, actor, _ = demo
    assert rt_runner.rig.rt.process.pid != os.getpid()
    with store.unit_of_work(actor) as repo:
        sid = rt_runner.recorder.session_id
        notes = [e.detail["detail"] for e in repo.list_events(sid) if e.kind == "note"]
        config = repo.load_session(sid).config
    assert any(n.startswith("real-time process: ") for n in notes), notes
    assert config["rig"]["realtime_process"]["notice"] == rt_runner.rig.notice


def test_estop_from_the_application_while_stimulating_no_update_after_stop(rt_runner):
    calibrated(rt_runner)
    stimulating(rt_runner)
    pressed = time.monotonic()
    rt_runner.estop("therapist pressed e-stop")
    assert rt_runner.wait(10)
    summary = rt_runner.trials[-1]
    assert summary.status == "aborted" and summary.abort_kind == "estop"
    wire = rt_runner.rig.rt.ask(Wire(summary.result.started_at))
    stop_at = _no_start_after_first_stop(wire, summary.result.started_at)
    assert stop_at >= pressed
    assert rt_runner.state is State.SAFE_STOP


def test_the_process_stops_stimulation_when_the_application_goes_silent(rt_runner):
    calibrated(rt_runner)
    stimulating(rt_runner)
    silent_from = time.monotonic()
    rt_runner.rig.rt.pause_heartbeat()
    assert rt_runner.wait(10)
    summary = rt_runner.trials[-1]
    assert summary.abort_kind == "heartbeat-lost"
    res = summary.result
    # the last heartbeat left at most one heartbeat interval before silent_from
    assert res.stop_written_at - silent_from <= HEARTBEAT_TIMEOUT_S + PERIOD
    assert res.stop_written_at - silent_from >= HEARTBEAT_TIMEOUT_S - HEARTBEAT_S
    wire = rt_runner.rig.rt.ask(Wire(res.started_at))
    _no_start_after_first_stop(wire, res.started_at)


def test_the_process_stops_stimulation_when_its_parent_is_killed(tmp_path):
    db = f"sqlite:///{tmp_path}/demo.db"
    wire_log = tmp_path / "wire.json"
    script = Path(__file__).with_name("rt_parent.py")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    parent = subprocess.Popen(
        [sys.executable, str(script), db, str(wire_log)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        session_id, child_pid = map(int, parent.stdout.readline().split()[1:])
        word, index = parent.stdout.readline().split()
        assert word == "STIMULATING"
        killed_at = time.monotonic()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(5)
        deadline = time.monotonic() + 20
        while not wire_log.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        parent.kill()
    log = json.loads(wire_log.read_text())
    frames = [(f["time"], f["command"], f["pulses"]) for f in log["frames"]]
    assert any(f[1] == START and f[0] < killed_at and max(f[2]) > 0 for f in frames)
    stop_at = _no_start_after_first_stop(frames, killed_at)
    # the channel ends at once when the parent dies; at the latest the heartbeat timeout
    assert stop_at - killed_at <= HEARTBEAT_TIMEOUT_S + PERIOD
    assert any(kind == "application-lost" for kind, _ in log["stops"])
    deadline = time.monotonic() + 10
    while _alive(child_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child_pid), "the real-time process outlived its application"
    from fesapp.demo import open_demo_store

    store, actor, _ = open_demo_store(db)
    try:
        with store.unit_of_work(actor) as repo:
            trials = {t.trial_index: t.status for t in repo.list_trials(session_id)}
    finally:
        store.close()
    stimulated = int(index)  # after the calibration, and any trial retried for timing (rt_retry)
    before = [trials.get(i) for i in range(stimulated)]
    assert before.count("complete") == 1 and set(before) <= {"complete", "aborted"}, trials
    assert trials.get(stimulated) in (None, "aborted"), trials  # never complete


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (not yet reaped by init) is gone as far as the devices are concerned
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _gil_holding_work(hold_s: float = 0.1) -> list[float]:
    """Data whose sort holds the GIL about `hold_s` on this machine (list.sort runs in C
    without releasing it): scaled from a measured sort, so the test means the same on any CPU;
    well below the 0.5 s after which the silence of the application is a fault of its own."""
    n = 100_000
    data = [random.random() for _ in range(n)]
    took = []
    for _ in range(3):
        t0 = time.perf_counter()
        sorted(data)
        took.append(time.perf_counter() - t0)
    scale = max(1.0, hold_s / max(min(took), 1e-4))
    return [random.random() for _ in range(min(int(n * scale), 5_000_000))]


def _hung_ui(runner):
    """A hung UI during one trial: its thread holds the interpreter ~0.1 s at a time, with
    short gaps (the heartbeat gets through, also when other processes compete for the CPU:
    seen missing its 0.5 s timeout with 5 ms gaps at load average 10), and never reads the
    live samples."""
    data = _gil_holding_work()
    done = threading.Event()

    def hog() -> None:
        while not done.is_set():
            sorted(data)
            time.sleep(0.02)

    thread = threading.Thread(target=hog)
    thread.start()
    try:
        return runner.run_trial()
    finally:
        done.set()
        thread.join()


def test_a_hung_application_does_not_delay_the_loop(rt_runner):
    """A hung UI that did delay the loop would abort every attempt (sensor-timeout): the
    retries only absorb a machine that, once, could not give the loop its periods, or, at a
    load average of 5, the hung UI's own heartbeat thread its 0.5 s (the process then stops by
    design: heartbeat-lost, not a delayed loop)."""
    calibrated(rt_runner)
    summary = with_retry(rt_runner, lambda: _hung_ui(rt_runner))
    assert summary.status == "complete", summary.abort_detail
    assert summary.samples == rt_runner.engine.config.N


def test_the_same_hung_application_stalls_a_loop_in_its_own_process(make_runner):
    """The control for the test above: with the loop on a thread of the application (the old
    design) the same hung UI holds it past the 50 ms staleness limit."""
    runner = make_runner(realtime=True, rt_process=False)
    assert not isinstance(runner.rig, RemoteRig)
    calibrated(runner)
    summary = _hung_ui(runner)
    gaps = summary.result.time[1:] - summary.result.time[:-1]
    assert summary.status == "aborted" or gaps.max() > 0.05


def test_every_fault_kind_through_the_process_boundary(rt_runner, demo):
    """Each fault of the in-process fault test, on the real clock in the real-time process:
    aborted at the fault, stop on the wire within a period (the link fault: the device's
    watchdog), stored, re-arm needed."""
    store, actor, _ = demo
    order = [k for k in KINDS if k != "serial-disconnect"] + ["serial-disconnect"]
    kept = [calibrated(rt_runner)]
    for kind in order:
        if rt_runner.state is State.SAFE_STOP:
            time.sleep(0.6)  # the therapist's pause: the injected 0.5 s dropout is over
            rearm(rt_runner)  # pressed again if the devices' recovery timed out under load

        def attempt(kind: str = kind):  # the fault goes to whichever trial runs next
            index = rt_runner.next_trial_index
            rt_runner.fault_plan = FaultPlan([FaultSpec(kind, index, FAULT_AT_S)], PERIOD)
            return rt_runner.run_trial()

        expected = {"sensor-dropout": "sensor-timeout"}.get(kind, kind)
        summary = with_retry(
            rt_runner, attempt, fault_sample=round(FAULT_AT_S / PERIOD), expected=expected
        )
        kept.append(summary)
        res = summary.result
        assert summary.status == "aborted" and summary.abort_kind == expected, summary
        # the samples up to the fault at 1.5 s (a dropout is noticed when the newest angle
        # passes the 50 ms limit; the arm crosses the window's edge soon after the offset)
        assert 145 <= summary.samples <= 160
        assert rt_runner.state is State.SAFE_STOP
        if kind != "serial-disconnect":
            wire = rt_runner.rig.rt.ask(Wire(res.started_at))
            stop_at = _no_start_after_first_stop(wire, res.started_at)
            assert stop_at - res.fault_at <= PERIOD
        else:  # the link is dead: the device's own 1.2 s watchdog stops it
            time.sleep(1.3)
        assert rt_runner.rig.rt.ask(Stimulating()) is False
    with store.unit_of_work(actor) as repo:
        trials = repo.list_trials(rt_runner.recorder.session_id)
    assert [t.status for t in trials] == [t.status for t in rt_runner.trials]
    assert [t.status for t in kept] == ["complete"] + ["aborted"] * len(order)
    retried = [t for t in rt_runner.trials if not any(t is k for k in kept)]
    assert all(is_timing_abort(t, round(FAULT_AT_S / PERIOD)) for t in retried), retried


@pytest.fixture
def pty_stimulator():
    """The RehaStim2 emulated outside the real-time process, in a process of its own, on a
    pseudo-terminal: the real serial driver in the real-time process talks to it over the pty."""
    emulator = EmulatorProcess()
    yield emulator, emulator.path
    emulator.close()


def test_real_serial_driver_to_an_emulator_in_another_process(make_runner, pty_stimulator):
    emulator, path = pty_stimulator
    runner = make_runner(realtime=True, hardware="bench", serial_url=path)
    assert runner.rig.description["stimulator"] == path
    calibrated(runner)
    summary = with_retry(runner, runner.run_trial)
    assert summary.status == "complete", summary.abort_detail
    assert max(p.pulse_width_us for e in emulator.received(START) for p in e.message.pulses) > 0
    stimulating(runner)
    pressed = time.monotonic()
    runner.estop("therapist pressed e-stop")
    assert runner.wait(10)
    assert runner.trials[-1].abort_kind == "estop"
    frames = [(e.time, int(e.command), ()) for e in emulator.received()]
    stop_at = _no_start_after_first_stop(frames, pressed)
    assert stop_at >= pressed and not emulator.stimulating


def test_a_killed_real_time_process_is_stopped_by_the_application_and_recorded(
    make_runner, pty_stimulator, demo
):
    """Issue 22: the real-time process dies mid-trial. The application's guard writes the
    stop on its own duplicate of the port (StopChannelListMode, ScienceMode2 v1.24 4.3) before
    the device's 1.2 s watchdog (2.3); the trial is stored aborted with the samples the process
    wrote into the live table and an honest cause."""
    store, actor, _ = demo
    emulator, path = pty_stimulator
    runner = make_runner(realtime=True, hardware="bench", serial_url=path)
    assert runner.rig.rt.guard.wait_line(5), "the process handed over no port"
    calibrated(runner)
    stimulating(runner)
    assert emulator.stimulating
    killed_at = time.monotonic()
    os.kill(runner.rig.rt.process.pid, signal.SIGKILL)
    assert runner.wait(20)
    summary = runner.trials[-1]
    assert summary.status == "aborted" and summary.abort_kind == "realtime-process"
    assert "stopped by the application" in summary.abort_detail, summary.abort_detail
    assert summary.samples > 100  # stimulating() waited for 100 samples
    assert runner.state is State.SAFE_STOP
    stops = [e.time for e in emulator.received(sm2.Command.STOP_CHANNEL_LIST_MODE)]
    assert any(killed_at <= t <= killed_at + 0.1 for t in stops), (killed_at, stops)
    # stopped by the application within 0.1 s (above), long before the device's own 1.2 s
    # watchdog (ScienceMode2 v1.24 2.3), which may expire later, the host silent since
    assert not emulator.stimulating
    with store.unit_of_work(actor) as repo:
        trials = repo.list_trials(runner.recorder.session_id)
    assert trials[-1].status == "aborted"
