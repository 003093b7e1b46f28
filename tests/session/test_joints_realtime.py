"""Multi-joint sessions (issue 25) on the real clock: the trial loop and the real drivers in the
real-time process, the emulated RehaStim2 (a channel per joint), one CiA 406 encoder emulator
per joint (each behind its own emulated SLCAN adapter on its own pty) and the coupled virtual
arm in the mock world, as single-joint real-clock sessions run (test_mock_world.py).

The world's emulator record is the wire, read through the world's proxy (`Wire`): each
stimulation update is a StartChannelListMode frame carrying one pulse width per channel of the
list, and StopChannelListMode ends stimulation on every channel of it (ScienceMode2 v1.24 4.3,
"Channel List Mode"). On a loaded machine a trial may abort for a timing reason; it is retried
and reported (`rt_retry`), every other outcome is asserted.
"""

from __future__ import annotations

import os
import pickle
import time

import numpy as np
import pytest

from fesapp.session.realtime.client import RemoteRig, adopt_state
from fesapp.session.realtime.live_table import SIZE, LiveTable
from fesapp.session.realtime.probe import PROBE_ENV
from fesapp.session.realtime.protocol import ProbeReport, Stimulating, Wire
from fesapp.session.safety.calibration import RampStepper
from fesapp.session.state import State
from fesapp.session.trial.ramp import OneChannel
from protocols import sciencemode2 as sm2
from tests.session.rt_retry import calibrated, is_timing_abort, rearm, with_retry

START = int(sm2.Command.START_CHANNEL_LIST_MODE)
STOP = int(sm2.Command.STOP_CHANNEL_LIST_MODE)


def _widths(wire, since: float = float("-inf")) -> np.ndarray:
    """The pulse widths of every StartChannelListMode frame since `since`, (frames, channels)."""
    return np.array([p for t, cmd, p in wire if cmd == START and t >= since])


def _voluntary(runner):
    """The voluntary trial, redone after a timing abort or a stall that left it not learnt."""
    for _ in range(3):
        summary = with_retry(runner, runner.calibrate)
        assert summary.status == "complete", summary.abort_detail
        if runner.voluntary_done:
            return summary
    raise AssertionError("the voluntary trial was never learnt from (missing samples)")


@pytest.mark.rt
def test_two_joints_run_through_the_real_time_process_and_the_mock_world(make_runner, demo):
    runner = make_runner(joints=("elbow", "wrist"), realtime=True)
    assert isinstance(runner.rig, RemoteRig)
    d = runner.rig.description
    rt_pid, world_pid = d["realtime_process"]["pid"], d["mock_world"]["pid"]
    assert len({os.getpid(), rt_pid, world_pid}) == 3
    joints = d["joints"]
    # the demo patient's limits name channel 1 the elbow's and 3 the wrist's (migration 0011)
    assert list(joints) == ["elbow", "wrist"] and [j["channel"] for j in joints.values()] == [1, 3]
    assert [j["node_id"] for j in joints.values()] == [1, 2]
    buses = [j["can"] for j in joints.values()]  # one SLCAN adapter, one pty per joint
    assert all(b.startswith("slcan:/dev/") for b in buses) and len(set(buses)) == 2

    voluntary = _voluntary(runner)
    assert voluntary.result.angle.shape == (400, 2)
    assert [j.joint for j in voluntary.joints] == ["elbow", "wrist"]

    # The elbow's ramp: channel 1 rises watched on the elbow, channel 3 at 0 us in every update
    since = time.monotonic()
    ramp = with_retry(runner, lambda: runner.calibrate_ramp(joint=0))
    assert ramp.status == "complete", ramp.abort_detail
    assert ramp.target_us is not None, ramp  # the findings came back from the process
    assert runner.map.channels[0].threshold_us == pytest.approx(60, abs=5)
    assert runner.map.channels[0].gain_us == pytest.approx(80, rel=0.2)
    widths = _widths(runner.rig.rt.ask(Wire(since)), since)
    assert widths.shape[1] == 2 and widths[:, 0].max() > 100 and widths[:, 1].max() == 0
    assert runner.joints_to_ramp == [1]
    runner.confirm_map("the test", "the elbow ramped, the wrist's configured map")

    summary = with_retry(runner, runner.run_trial)
    assert summary.status == "complete", summary.abort_detail
    res = summary.result
    assert res.angle.shape == (400, 2) and res.pulse_us.shape == (400, 2)
    assert (_widths(runner.rig.rt.ask(Wire(res.started_at))).max(axis=0) > 0).all()
    # each joint went beyond what the patient did alone, towards its own target (the last
    # 0.1 s: a missed sample is NaN)
    final, alone = (np.nanmean(r.angle[-10:], axis=0) for r in (res, voluntary.result))
    assert (final > alone + 0.1).all(), (final, alone)
    assert all(j.k_shown is not None for j in summary.joints)

    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        config = repo.load_session(runner.recorder.session_id).config
    assert config["hardware"]["rt_process"] is True and config["hardware"]["mock_world"] is True
    assert config["rig"]["mock_world"]["pid"] == world_pid
    assert list(config["rig"]["mock_world"]["encoder_ptys"]) == ["elbow", "wrist"]


PERIOD_MS = 10.0


@pytest.mark.rt
def test_three_joints_on_the_real_clock_read_every_joint_within_each_sample(
    make_runner, monkeypatch
):
    """The 3-joint real-clock trial (issue 25) with `fesapp bench realtime`'s probe on: each
    sample reads the three encoders (one after the other, each draining what its adapter's pty
    holds) well inside the period, and the trial completes without the loop losing its time.

    The loop used to miss 20-40 deadlines a trial: each encoder's drain ended with a select of
    its empty pty, which waits in the kernel for the tty's flip-buffer worker (a kworker of
    normal priority, starved on a loaded machine), one encoder's read blocked 20-100 ms
    (drivers.can_encoder.driver.nothing_arrived; the stimulator's write had the same wait,
    drivers.serial_write). Structural checks only: the per-joint reads are timed and in the
    median they take a small part of the period; the tail is the machine's (a loaded host, other
    real-time processes), so a trial may be retried for a timing abort (`rt_retry`) and its
    missed samples are bounded loosely."""
    monkeypatch.setenv(PROBE_ENV, "1")  # read by the real-time process when it starts
    joints = ("shoulder", "elbow", "wrist")
    runner = make_runner(joints=joints, realtime=True)
    assert [j["node_id"] for j in runner.rig.description["joints"].values()] == [1, 2, 3]

    summary = with_retry(runner, runner.calibrate)  # the voluntary trial: 400 samples
    assert summary.status == "complete", summary.abort_detail
    assert summary.result.angle.shape == (400, 3)
    assert summary.result.missing_samples < 40, summary.missing_note  # 10 %: the loop kept time

    report = runner.rig.rt.ask(ProbeReport())
    runs = [r for r in report["phases"] if r["samples"] >= 100]
    assert runs, report["phases"]
    for run in runs:  # every loop run, the completed one and any retried before it
        parts = run["sensor_parts"]
        assert list(parts) == list(joints)  # each joint's read timed in every sample
        assert all(p["read_ms"]["n"] == run["samples"] for p in parts.values())
        # the three reads of a sample together: well inside the period in the median
        assert run["sensor_read_ms"]["p50"] < PERIOD_MS / 2, run
        assert sum(p["read_ms"]["p50"] for p in parts.values()) < PERIOD_MS / 2, run
        assert run["sample_work_ms"]["p50"] < PERIOD_MS / 2, run


def _both_channels_stimulating(runner, timeout: float = 30.0) -> dict:
    """Start a trial; return its live view once both channels deliver pulses, or {} when the
    trial ended first."""
    runner.start_trial()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        live = runner.live()
        if live is not None and len(live["time"]) > 50 and (live["pulse_us"].max(axis=0) > 0).all():
            return live
        if runner.wait(0.005):
            return {}
    raise AssertionError("the trial never stimulated on both channels")


@pytest.mark.rt
def test_the_estop_stops_every_channel_and_the_live_view_has_every_joint(make_runner):
    runner = make_runner(joints=("shoulder", "elbow"), realtime=True)
    calibrated(runner)
    live = {}
    for _ in range(3):
        live = _both_channels_stimulating(runner)
        if live:
            break
        summary = runner.trials[-1]
        assert is_timing_abort(summary), f"the trial ended first: {summary}"
        rearm(runner)
    assert live, "no trial stimulated on both channels"
    n = len(live["time"])
    for key in ("angle", "reference", "applied_input", "pulse_us", "requested_input"):
        assert live[key].shape == (n, 2), key  # (n, joints), as the in-process loop's
    ok = ~np.isnan(live["angle"]).any(axis=1)
    assert not np.allclose(live["angle"][ok, 0], live["angle"][ok, 1])  # two joints, not one
    assert np.allclose(live["reference"], runner.last_update.reference[:n])

    pressed = time.monotonic()
    runner.estop("therapist pressed e-stop")
    assert runner.wait(10)
    summary = runner.trials[-1]
    assert summary.status == "aborted" and summary.abort_kind == "estop"
    assert runner.state is State.SAFE_STOP
    wire = runner.rig.rt.ask(Wire(summary.result.started_at))
    stop_at = next(i for i, f in enumerate(wire) if f[1] == STOP)
    # StopChannelListMode ends every channel of the list; no update of any channel after it
    assert wire[stop_at][0] >= pressed
    assert [f for f in wire[stop_at:] if f[1] == START] == []
    assert (_widths(wire[:stop_at]).max(axis=0) > 0).all()  # both were stimulating before it
    assert runner.rig.rt.ask(Stimulating()) is False

    rearm(runner)
    after = with_retry(runner, runner.run_trial)
    assert after.status == "complete", after.abort_detail


def test_the_live_table_carries_every_joint_and_a_single_joint_as_before():
    import multiprocessing as mp

    table = LiveTable(mp.get_context("spawn").RawArray("d", SIZE))
    table.begin(7, 3)
    for t in range(5):
        y = np.array([0.1, 0.2, 0.3]) * t
        table.write(t, t * 0.01, y, y + 1, y * 2, np.array([10, 20, 30]) * t, y, [30, 30, 30])
    out = table.read(7)
    assert out["angle"].shape == (5, 3) and out["pulse_us"].dtype == np.int64
    assert np.allclose(out["angle"][4], [0.4, 0.8, 1.2])
    assert np.allclose(out["reference"][4], [1.4, 1.8, 2.2])
    assert out["pulse_us"][4].tolist() == [40, 80, 120]
    table.begin(8, 1)  # single joint, single channel: as it was
    table.write(0, 0.0, 0.5, np.array([2.0]), np.array([0.3]), np.array([90]))
    out = table.read(8)
    assert out["angle"].shape == (1, 1) and out["angle"][0, 0] == 0.5
    with pytest.raises(ValueError, match="1 to 8 channels"):
        table.begin(9, 9)


def test_a_multi_joint_ramp_comes_back_into_the_ramp_that_reads_its_findings():
    """The worker returns its own copy of the plan's stepper: its state goes into the caller's
    objects in place, so the RampStepper inside the one-channel wrapper is the CalibrationRamp's
    (a shallow copy of the wrapper's attributes left it as it was before the ramp)."""
    ramp = RampStepper(50.0, 0.01, 400.0, 1.0)
    wrapper = OneChannel(ramp, 1, 2)
    there = pickle.loads(pickle.dumps(wrapper))  # what the real-time process ran
    for t in range(300):
        there.input(t)
        there.update(t, np.array([0.0, 100.0]), np.array([0.0, 0.002 * t]))
    adopt_state(wrapper, pickle.loads(pickle.dumps(there)))
    assert wrapper.ramp is ramp and ramp.reached > 0.1 and ramp.rest is not None
    assert ramp.reached == there.ramp.reached and ramp._angles == there.ramp._angles


@pytest.mark.rt
def test_the_joints_devices_can_be_threads_of_the_real_time_process_for_comparison(
    make_runner, demo
):
    runner = make_runner(joints=("elbow", "wrist"), realtime=True, mock_world=False)
    assert isinstance(runner.rig, RemoteRig)
    d = runner.rig.description
    assert "mock_world" not in d
    assert [j["can"].split(":")[0] for j in d["joints"].values()] == ["virtual", "virtual"]
    summary = _voluntary(runner)
    assert summary.result.angle.shape == (400, 2)
    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        hardware = repo.load_session(runner.recorder.session_id).config["hardware"]
    assert hardware["rt_process"] is True and hardware["mock_world"] is False


def test_a_simulated_joints_session_records_that_it_ran_in_one_process(make_runner, demo):
    runner = make_runner(joints=("elbow", "wrist"))
    assert not isinstance(runner.rig, RemoteRig) and runner.rig.simulated
    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        hardware = repo.load_session(runner.recorder.session_id).config["hardware"]
    assert hardware["rt_process"] is False and hardware["mock_world"] is False


def test_a_trial_in_the_process_has_no_live_view_before_its_first_sample():
    """As the in-process loop's: None, not (0, joints) arrays a view cannot reshape."""
    import multiprocessing as mp

    from fesapp.session.realtime.client import TrialHandle

    table = LiveTable(mp.get_context("spawn").RawArray("d", SIZE))

    class _Rt:
        def live(self, seq):
            return table.read(seq)

    handle = TrialHandle(_Rt(), 3, None)  # type: ignore[arg-type]
    assert handle.live() is None  # another trial's table
    table.begin(3, 2)
    assert handle.live() is None  # begun, no sample yet
    table.write(0, 0.0, np.array([0.1, 0.2]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert handle.live()["angle"].shape == (1, 2)
