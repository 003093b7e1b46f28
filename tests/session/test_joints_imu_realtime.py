"""IMU joints in multi-joint sessions on the real clock (issue 25): the loop and the real
drivers in the real-time process (the XsensImu driver, polled, on each segment's MTi pty; a
CanEncoder through python-can's slcan for an encoder joint), the emulated devices and the
coupled virtual arm in the mock world, each MTi emulator (drivers/mock/xsens.py) on its own pty
fed by the segment pose the arm sets each tick (fesapp.session.world.joints.ImuPtys).

The truth is the world's: the joint angles its arm set at each tick (`ArmAngles`, on
CLOCK_MONOTONIC as the loop's times). On a loaded machine a trial may abort for a timing
reason; it is retried and reported (`rt_retry`), every other outcome is asserted, as in
test_joints_realtime.py.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.realtime.client import RemoteRig
from fesapp.session.realtime.protocol import ArmAngles, Stimulating, Wire
from fesapp.session.state import State
from protocols import sciencemode2 as sm2
from tests.session.rt_retry import calibrated, rearm, with_retry

START = int(sm2.Command.START_CHANNEL_LIST_MODE)
STOP = int(sm2.Command.STOP_CHANNEL_LIST_MODE)
PERIOD = 0.01
RMS_LIMIT_DEG = 3.0  # the IMU joint vs the world's arm: the sensors' noise, drift and age
FAULT_AT_S = 1.5


def _truth_at(runner, result) -> np.ndarray:
    """The world's joint angles [rad] in force at each of the trial's samples (the last tick at
    or before the sample's time), (samples, joints)."""
    ticks = runner.rig.rt.ask(ArmAngles(result.started_at - 1.0))
    times = np.array([t for t, _ in ticks])
    angles = np.array([a for _, a in ticks])
    at = np.searchsorted(times, result.started_at + result.time, side="right") - 1
    assert (at >= 0).all(), "the world's record does not reach back to the trial's start"
    return angles[at]


def _rms_deg(result, truth: np.ndarray) -> np.ndarray:
    err = result.angle - truth
    ok = ~np.isnan(err).any(axis=1)  # a missed sample is NaN
    return np.degrees(np.sqrt(np.mean(err[ok] ** 2, axis=0)))


@pytest.mark.rt
def test_an_imu_joint_follows_the_arm_on_the_real_clock(make_runner, demo):
    """The elbow on its two MTi (upper arm -> forearm), the wrist on its encoder: the rest pose
    is zeroed through the real-time process, the voluntary trial and a stimulated trial
    complete, and the elbow's angle the loop acted on is within a few degrees RMS of the angle
    the world's arm had (the wrist's encoder: its counts and the read's age only)."""
    runner = make_runner(joints=("elbow", "wrist"), joint_sensors=("imu", "encoder"),
                         realtime=True)  # fmt: skip
    assert isinstance(runner.rig, RemoteRig)
    d = runner.rig.description
    assert len({os.getpid(), d["realtime_process"]["pid"], d["mock_world"]["pid"]}) == 3
    elbow, wrist = d["joints"]["elbow"], d["joints"]["wrist"]
    assert elbow["sensor"] == "imu" and elbow["segments"] == ["upper_arm", "forearm"]
    assert all(p.startswith("/dev/") for p in elbow["imu"].values())
    assert wrist["sensor"] == "encoder" and wrist["can"].startswith("slcan:/dev/")
    assert wrist["node_id"] == 2
    assert list(d["mock_world"]["imu_ptys"]) == ["upper_arm", "forearm"]
    assert list(d["mock_world"]["encoder_ptys"]) == ["wrist"]
    imus = d["devices"]["imu"]  # what each MTi said when the real-time process opened it
    assert list(imus) == ["imu upper_arm", "imu forearm"]
    assert all(i["rate_hz"] == 100 and i["product_code"] == "MTi-630-8A1G6" for i in imus.values())

    rest = runner.rest_pose  # zeroed after connect, in the real-time process
    assert rest is not None and [j["joint"] for j in rest["rest_pose"]] == ["elbow"]
    assert rest["rest_pose"][0]["samples"] >= 50 and rest["residual_motion_deg"] < 1.5, rest
    assert [(j, s.zeroed) for j, s in runner.rig.imu_joints()] == [("elbow", True)]

    voluntary = calibrated(runner)
    summary = with_retry(runner, runner.run_trial)
    assert summary.status == "complete", summary.abort_detail
    for trial in (voluntary, summary):
        res = trial.result
        truth = _truth_at(runner, res)
        rms = _rms_deg(res, truth)
        print(f"\ntrial {trial.index}: RMS vs the world's arm [deg]: elbow (imu) {rms[0]:.3f}, "
              f"wrist (encoder) {rms[1]:.3f}; missing {res.missing_samples}")  # fmt: skip
        assert rms[0] <= RMS_LIMIT_DEG and rms[1] <= RMS_LIMIT_DEG, rms
        # the elbow moved (the comparison is not of a still arm)
        assert np.ptp(truth[:, 0]) > math.radians(8), np.degrees(np.ptp(truth, axis=0))

    # a second zeroing between trials: the arm brought to rest and held there, relaxed
    again = runner.zero_rest_pose()
    assert again is not None and again["residual_motion_deg"] < 1.5, again


@pytest.mark.rt
def test_a_silent_imu_aborts_the_real_clock_trial_with_stimulation_stopped(make_runner):
    """`--fault sensor-dropout` on a session of IMU joints only (shoulder: trunk -> upper arm,
    elbow: upper arm -> forearm): every MTi of the world stops sending for 0.5 s, the angle
    ages, the trial aborts for the sensor at the fault, StopChannelListMode on the wire within a
    period and nothing delivered after; the re-arm and the next trial complete."""
    runner = make_runner(joints=("shoulder", "elbow"), joint_sensors=("imu", "imu"),
                         realtime=True)  # fmt: skip
    calibrated(runner)

    def attempt():
        index = runner.next_trial_index
        runner.fault_plan = FaultPlan([FaultSpec("sensor-dropout", index, FAULT_AT_S)], PERIOD)
        return runner.run_trial()

    summary = with_retry(runner, attempt, fault_sample=round(FAULT_AT_S / PERIOD))
    res = summary.result
    assert summary.status == "aborted", summary
    assert summary.abort_kind in ("sensor-timeout", "sensor-fault"), summary
    print(f"\nsilent IMU: {summary.abort_kind} after {summary.samples} samples: "
          f"{summary.abort_detail}")  # fmt: skip
    assert 145 <= summary.samples <= 165, summary.samples
    assert runner.state is State.SAFE_STOP
    frames = [f for f in runner.rig.rt.ask(Wire(res.started_at)) if f[0] >= res.started_at]
    stop_at = next(i for i, f in enumerate(frames) if f[1] == STOP)
    assert [f for f in frames[stop_at:] if f[1] == START] == []
    assert frames[stop_at][0] - res.fault_at <= PERIOD
    assert runner.rig.rt.ask(Stimulating()) is False

    runner.fault_plan = None
    time.sleep(0.6)  # the therapist's pause: the injected 0.5 s silence is over
    rearm(runner)
    after = with_retry(runner, runner.run_trial)
    assert after.status == "complete", after.abort_detail


@pytest.mark.rt
def test_the_imus_can_be_threads_of_the_real_time_process_for_comparison(make_runner):
    """`mock_world=False`: the MTi emulators are threads of the real-time process behind
    `mock-xsens://` URLs (the encoders on virtual buses), zeroed and read there the same way."""
    runner = make_runner(joints=("elbow", "wrist"), joint_sensors=("imu", "encoder"),
                         realtime=True, mock_world=False)  # fmt: skip
    assert isinstance(runner.rig, RemoteRig) and "mock_world" not in runner.rig.description
    elbow = runner.rig.description["joints"]["elbow"]
    assert all(url.startswith("mock-xsens://") for url in elbow["imu"].values())
    assert runner.rest_pose is not None and runner.rest_pose["residual_motion_deg"] < 1.5
    summary = calibrated(runner)
    assert summary.status == "complete" and summary.result.angle.shape == (400, 2)
