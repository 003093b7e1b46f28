"""IMU joints in multi-joint mock sessions (issue 25), simulated clock: a joint's angle from two
emulated Xsens MTi (drivers/mock/xsens.py behind mock-xsens://NAME) read by the real XsensImu
driver (polled) as one ImuJointSensor, the segments posed by the coupled arm each tick; the
rest-pose zeroing after connect; a silent IMU ends the trial as a late encoder angle does.

Device behaviour asserted here, from the vendor's "MT Low Level Communication Protocol
Documentation" as docs/imu.md reads it: a device powered up without a WakeUpAck goes to
Measurement State with its stored configuration ("WakeUp and State messages"); GoToConfig is
valid in both states; while measuring it sends MTData2 at the configured rate ("MTData2"), so a
device that sends none is silent (the driver's ImuStale, docs/imu.md "The driver")."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from drivers.xsens.angle_sensor import RestPoseError
from fesapp.session.faults import FaultPlan
from fesapp.session.joints import parse_joint_sensors
from fesapp.session.setup import SessionConfig, build_session
from fesapp.session.state import State

RMS_TARGET_DEG = 1.0  # issue 25: IMU joint angle vs the virtual arm's truth


@pytest.fixture
def imu_runner(demo):
    store, actor, patient_id = demo
    runners = []

    def make(text: str, **config):
        joints, sensors = parse_joint_sensors(text)
        cfg = SessionConfig(joints=joints, joint_sensors=sensors, **config)
        runner = build_session(store, actor, patient_id, cfg)
        runners.append(runner)
        return runner

    yield make
    for r in runners:
        if r.state is not State.ENDED:
            r.end()
        r.close()


def _record_truth(rig) -> dict[float, np.ndarray]:
    """The pose's joint angles after each world tick (what every sensor was shown), by time."""
    truth: dict[float, np.ndarray] = {}
    tick = rig.world_tick
    pose = rig.encoder_emulator.imus.pose

    def recorded(now: float, *, move_arm: bool = True) -> None:
        tick(now, move_arm=move_arm)
        truth[round(now, 6)] = np.array([pose.angle(j) for j in rig.sensor.joints])

    rig.world_tick = recorded
    return truth


def _ready(runner) -> None:
    assert runner.calibrate().status == "complete" and runner.voluntary_done
    runner.confirm_map("the test", "the configured map of every channel")


def test_parse_the_sensor_after_a_colon():
    assert parse_joint_sensors("shoulder:imu, elbow,wrist:imu") == (
        ("shoulder", "elbow", "wrist"),
        ("imu", "encoder", "imu"),
    )
    assert parse_joint_sensors("elbow:encoder,wrist") == (("elbow", "wrist"), ("encoder",) * 2)
    with pytest.raises(ValueError, match="unknown sensor 'gps' for the elbow"):
        parse_joint_sensors("elbow:gps,wrist")
    with pytest.raises(ValueError, match="unknown joint 'knee'"):
        parse_joint_sensors("knee:imu,wrist")


@pytest.mark.parametrize(
    "text", ["shoulder:imu,elbow,wrist:imu", "shoulder:imu,elbow:imu,wrist:imu"]
)
def test_imu_joints_follow_the_arm_within_a_degree(imu_runner, demo, text):
    """Shoulder and wrist on IMUs (trunk -> upper arm, forearm -> hand), the elbow on its
    encoder, or on IMUs too (upper arm -> forearm: the upper-arm and forearm MTi each serve two
    joints): the trials complete, and each IMU joint's angle the loop acted on is within 1 deg
    RMS of the coupled arm's angle that posed the segments (emulator's default noise 0.25 deg
    per sensor and heading drift, sensors mounted at arbitrary rotations)."""
    runner = imu_runner(text)
    _, sensors = parse_joint_sensors(text)
    imu_joints = [j for j, k in zip(("shoulder", "elbow", "wrist"), sensors, strict=True)
                  if k == "imu"]  # fmt: skip
    rest = runner.rest_pose
    assert rest is not None and [j["joint"] for j in rest["rest_pose"]] == imu_joints
    assert all(j["samples"] >= 95 and j["motion_deg"] < 1.5 for j in rest["rest_pose"]), rest
    truth = _record_truth(runner.rig)
    _ready(runner)
    errors = []
    for _ in range(2):
        summary = runner.run_trial()
        assert summary.status == "complete", summary.abort_detail
        res = summary.result
        shown = np.array([truth[round(res.started_at + t, 6)] for t in res.time])
        errors.append(res.angle - shown)
    err = np.vstack(errors)
    rms = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    names = ("shoulder", "elbow", "wrist")
    shown_rms = ", ".join(f"{j} ({k}) {r:.3f}" for j, k, r in zip(names, sensors, rms, strict=True))
    print(f"\nRMS vs the arm [deg]: {shown_rms} over {len(err)} samples; max "
          f"{np.degrees(np.abs(err).max(axis=0)).round(3)}")  # fmt: skip
    for r, kind in zip(rms, sensors, strict=True):
        assert r <= (RMS_TARGET_DEG if kind == "imu" else 0.1)  # an encoder: its counts only
    # the joints moved (a reach of about a radian each): the comparison is not of a still arm
    assert all(np.ptp(res.angle[:, j]) > math.radians(20) for j in range(3))
    # the rig description and the session's record say each joint's sensor
    joints = runner.rig.description["joints"]
    assert tuple(joints[j]["sensor"] for j in ("shoulder", "elbow", "wrist")) == sensors
    assert joints["shoulder"]["segments"] == ["trunk", "upper_arm"]
    assert joints["wrist"]["imu"]["hand"].startswith("mock-xsens://")
    imus = runner.rig.description["devices"]["imu"]  # what each MTi said at open
    assert list(imus) == ["imu trunk", "imu upper_arm", "imu forearm", "imu hand"]
    assert imus["imu hand"]["product_code"] == "MTi-630-8A1G6"
    assert imus["imu hand"]["rate_hz"] == 100 and len(imus["imu hand"]["device_id"]) == 8
    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        session = repo.get_session(runner.recorder.session_id)
        events = repo.list_events(runner.recorder.session_id)
    assert tuple(j["sensor"] for j in session.config["joints"]) == sensors
    assert session.config["rig"]["joints"]["elbow"]["sensor"] == sensors[1]
    notes = [e.detail for e in events if e.kind == "note" and "rest pose" in e.detail["detail"]]
    assert len(notes) == 1 and notes[0]["residual_motion_deg"] == rest["residual_motion_deg"]


class _SilenceAt(FaultPlan):
    """At sample `at` of the next trial one emulated MTi sends nothing for `seconds`."""

    def __init__(self, emulator, at: int, seconds: float) -> None:
        super().__init__([], 0.01)
        self.emulator, self.at, self.seconds = emulator, at, seconds

    def prepare(self, trial, rig, loop, stepper):
        def inject(sample: int) -> None:
            if sample == self.at:
                self.emulator.silence(self.seconds)

        loop.fault_injector = inject
        return stepper


def test_a_silent_imu_aborts_the_trial_as_a_late_encoder_angle_does(imu_runner):
    """The forearm's MTi stops sending MTData2 (vendor "MTData2": one at every period of the
    configured rate, so none is a silent device): the elbow's angle ages, and the trial ends
    `sensor-timeout` within the staleness limit, stimulation off, as the encoder's dropout
    (tests/session/test_mock_session.py). After the re-arm the next trial completes."""
    runner = imu_runner("elbow:imu,wrist")
    _ready(runner)
    forearm = runner.rig.encoder_emulator.imus.emulators["forearm"]
    runner.fault_plan = _SilenceAt(forearm, at=150, seconds=0.5)
    summary = runner.run_trial()
    assert summary.status == "aborted" and summary.abort_kind == "sensor-timeout", summary
    limit = runner.settings.sensor_stale_s / runner.settings.period_s
    assert 150 < summary.samples <= 150 + limit + 2, summary.samples
    assert runner.state is State.SAFE_STOP and not runner.rig.emulator.stimulating
    runner.fault_plan = None
    runner.rearm()
    assert runner.run_trial().status == "complete"


def test_the_rest_pose_is_refused_when_the_arm_moves(imu_runner, demo):
    """A zeroing with the elbow bending 20 deg/s: RestPoseError naming the joint and the
    movement, recorded as a note; the joint keeps the zero it had."""
    runner = imu_runner("elbow:imu,wrist")
    rig = runner.rig
    pose = rig.encoder_emulator.imus.pose
    sensor = dict(rig.imu_joints())["elbow"]
    q_rest = sensor.joint.q_rest
    tick, start = rig.world_tick, rig.clock.now()

    def moving(now: float, *, move_arm: bool = True) -> None:
        pose.set_angle("elbow", math.radians(20) * (now - start))
        tick(now, move_arm=move_arm)

    rig.world_tick = moving
    with pytest.raises(RestPoseError, match="elbow: the arm moved during the rest-pose") as info:
        runner.zero_rest_pose()
    assert info.value.motion_deg is not None and info.value.motion_deg > 5
    assert "hold the rest pose still and zero again" in str(info.value)
    assert sensor.zeroed and sensor.joint.q_rest == q_rest
    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        notes = [e.detail["detail"] for e in repo.list_events(runner.recorder.session_id)]
    assert any(n.startswith("rest-pose zeroing refused: elbow: the arm moved") for n in notes)
    rig.world_tick = tick
    pose.set_angle("elbow", 0.0)
    assert runner.zero_rest_pose()["rest_pose"][0]["joint"] == "elbow"


def test_a_session_without_imu_joints_has_no_zeroing(imu_runner):
    runner = imu_runner("elbow,wrist")
    assert runner.rest_pose is None and runner.zero_rest_pose() is None
    assert runner.rig.encoder_emulator.imus.emulators == {}


class _ResetAt(_SilenceAt):
    """At sample `at` of the next trial one emulated MTi restarts (a power dip)."""

    def prepare(self, trial, rig, loop, stepper):
        def inject(sample: int) -> None:
            if sample == self.at:
                self.emulator.reset()

        loop.fault_injector = inject
        return stepper


def test_a_restarted_imu_is_zeroed_again_at_the_rearm(imu_runner, demo):
    """The forearm's MTi restarts mid-trial: its WakeUp while measuring (vendor "WakeUp and
    State messages") is the driver's ImuReset, the trial ends `sensor-fault`, the elbow has no
    trusted angle. The re-arm waits for the device to measure again (boot and the unanswered
    500 ms wake-up window), zeroes the rest pose again (a second note), and the next trial
    completes."""
    runner = imu_runner("elbow:imu,wrist")
    _ready(runner)
    forearm = runner.rig.encoder_emulator.imus.emulators["forearm"]
    runner.fault_plan = _ResetAt(forearm, at=120, seconds=0.0)
    summary = runner.run_trial()
    assert summary.status == "aborted" and summary.abort_kind == "sensor-fault", summary
    assert "restarted" in (summary.abort_detail or "")
    elbow = dict(runner.rig.imu_joints())["elbow"]
    assert not elbow.zeroed
    runner.fault_plan = None
    runner.rearm()
    assert elbow.zeroed and forearm.resets == 1
    assert runner.run_trial().status == "complete"
    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        notes = [e.detail["detail"] for e in repo.list_events(runner.recorder.session_id)]
    assert sum(n.startswith("rest pose zeroed (elbow)") for n in notes) == 2, notes


def test_the_command_runs_a_session_with_an_imu_joint(tmp_path):
    env = {**os.environ, "FESAPP_DEMO_DB": f"sqlite:///{tmp_path / 'demo.db'}",
           "FESAPP_LOG_DIR": str(tmp_path)}  # fmt: skip
    run = subprocess.run(
        [sys.executable, "-m", "fesapp", "session", "--mock", "--joints", "elbow:imu,wrist",
         "--trials", "1", "--no-ramp"],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    assert "elbow (triceps, channel 1, imu), wrist (wrist extensors, channel 3)" in lines[0]
    assert lines[1].startswith("rest pose zeroed: elbow 100 samples, residual motion 0."), lines
    assert sum(line.startswith("trial ") and "complete" in line for line in lines) == 2, lines
