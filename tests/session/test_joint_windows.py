"""Per-joint angle windows (the channel rows of the patient's limits): the supervisor holds
joint j to the window of its channel j, else to the limits' window; a joint outside its own
window stops the trial, naming the joint and its window, although the limits' window is wider;
a single-joint session is held to its channel's window, and nothing changes without one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import AngleSample, JointAngles
from fesapp.session.safety.stimmap import ChannelCalibration, StimulationMap
from fesapp.session.safety.supervisor import SafetyStop, SafetySupervisor
from fesapp.store.limits import ChannelLimit, SafetyLimits
from fesapp.wording import abort_reason_sentence, abort_sentence, degrees_text

R = math.radians
JOINTS = ("shoulder", "elbow", "wrist")


def limits(*channels: ChannelLimit) -> SafetyLimits:
    return SafetyLimits(
        channels=channels or tuple(ChannelLimit(c, 40, 400) for c in (1, 2, 3)),
        max_frequency_hz=40.0,
        max_pulse_width_step_us=80,
        angle_min_rad=-0.35,  # -20 deg
        angle_max_rad=2.6,  # 149 deg
        max_trial_s=10.0,
        max_session_s=3600.0,
    )


def supervisor(lim: SafetyLimits, channels=(1, 2, 3)) -> SafetySupervisor:
    smap = StimulationMap(tuple(ChannelCalibration(c, 60, 80, 30) for c in channels))
    sup = SafetySupervisor(lim, 0.01, smap, 25.0)
    sup.begin_trial(0.0)
    return sup


WINDOWED = limits(
    ChannelLimit(1, 40, 400, R(-10), R(150)),  # shoulder flexion
    ChannelLimit(2, 40, 400),  # the elbow: the limits' window
    ChannelLimit(3, 40, 400, R(-30), R(70)),  # wrist extension
)


def _stop(sup, angles) -> SafetyStop:
    with pytest.raises(SafetyStop) as err:
        sup.check_sensor(1.0, JointAngles(tuple(angles), 1.0, JOINTS))
    return err.value


def test_a_joint_outside_its_own_window_stops_although_the_limits_window_is_wider():
    sup = supervisor(WINDOWED)
    inside = (R(149.5), R(148), R(69))  # each inside its own window
    assert np.allclose(sup.check_sensor(1.0, JointAngles(inside, 1.0, JOINTS)), inside)
    stop = _stop(sup, (R(60), R(50), R(80)))  # 80 deg: inside -20..149, outside -30..70
    assert stop.kind == "angle-out-of-range"
    assert stop.detail == (
        "wrist angle 1.396 rad outside the wrist window [-0.524, 1.222] rad (channel 3)"
    )
    # the therapist reads it in degrees, the joint named
    reason = f"{stop.kind}: {stop.detail}"
    assert abort_reason_sentence(reason) == (
        "The wrist left the patient's allowed joint-angle window, so stimulation was stopped. "
        "(wrist angle 80.0° outside the wrist window [-30.0°, 70.0°] (channel 3))"
    )
    assert abort_sentence(stop.kind, stop.detail).startswith("The wrist left")
    # the shoulder's own window reaches past the limits' 149 deg; below it, its -10 deg
    assert "shoulder window [-0.175, 2.618] rad (channel 1)" in _stop(sup, (R(-15), 0, 0)).detail
    # a joint whose channel has no window of its own: the limits' window, worded as before
    elbow = _stop(sup, (0, R(150), 0))
    assert elbow.detail == "elbow angle 2.618 rad outside [-0.350, 2.600] rad"
    assert degrees_text(elbow.detail) == "elbow angle 150.0° outside [-20.1°, 149.0°]"
    nan = _stop(sup, (0, 0, float("nan")))
    assert nan.kind == "angle-out-of-range" and nan.detail.startswith("wrist angle nan rad")


def test_joint_j_is_held_to_the_window_of_the_maps_channel_j():
    # the wrist on channel 1 (--joints wrist,...): channel 1's window is the wrist's now
    sup = supervisor(WINDOWED, channels=(3, 1))
    sample = JointAngles((R(60), R(120)), 1.0, ("wrist", "elbow"))
    assert np.allclose(sup.check_sensor(1.0, sample), (R(60), R(120)))
    with pytest.raises(SafetyStop, match=r"elbow angle 2\.705 rad outside the elbow window"):
        sup.check_sensor(1.0, JointAngles((R(60), R(155)), 1.0, ("wrist", "elbow")))


def test_a_sample_with_more_joints_than_channels_stops():
    sup = supervisor(WINDOWED, channels=(1, 2))
    stop = _stop(sup, (0, 0, 0))
    assert stop.kind == "limit-violation" and "3 joint angles for 2 stimulation channels" in (
        stop.detail
    )


def test_a_single_joint_is_held_to_its_channels_window_and_unchanged_without_one():
    plain = supervisor(limits(ChannelLimit(1, 40, 400)), channels=(1,))
    assert plain.check_sensor(1.0, AngleSample(2.55, 1.0)) == 2.55
    with pytest.raises(SafetyStop) as err:
        plain.check_sensor(1.0, AngleSample(2.65, 1.0))
    assert err.value.detail == "angle 2.650 rad outside [-0.350, 2.600] rad"  # as before
    own = supervisor(limits(ChannelLimit(1, 40, 400, R(-10), R(120))), channels=(1,))
    assert own.check_sensor(1.0, AngleSample(R(119), 1.0)) == R(119)
    with pytest.raises(SafetyStop) as err:
        own.check_sensor(1.0, AngleSample(R(125), 1.0))  # inside the limits' 149 deg
    assert err.value.detail == "angle 2.182 rad outside the channel 1 window [-0.175, 2.094] rad"
    assert abort_sentence("angle-out-of-range", err.value.detail).startswith("The elbow left")


# --- in a session on the mock rig (simulated clock) ------------------------------------------


def _set_channel_window(demo, channel: int, lo_deg: float, hi_deg: float) -> SafetyLimits:
    from dataclasses import replace

    from fesapp.store.patients import limits_of

    store, actor, patient_id = demo
    with store.unit_of_work(actor) as repo:
        lim = limits_of(repo.current_limits(patient_id))
        channels = tuple(
            replace(c, angle_min_rad=R(lo_deg), angle_max_rad=R(hi_deg))
            if c.channel == channel else c
            for c in lim.channels
        )  # fmt: skip
        repo.set_limits(patient_id, replace(lim, channels=channels))
        return limits_of(repo.current_limits(patient_id))


def test_a_joint_whose_reach_leaves_its_own_window_is_refused_before_the_session(demo):
    from fesapp.session.setup import SessionConfig, SessionConfigError, build_session

    _set_channel_window(demo, 3, -30, 30)  # the wrist's reach is 34.4 deg
    store, actor, patient_id = demo
    with pytest.raises(SessionConfigError) as err:
        build_session(store, actor, patient_id, SessionConfig(joints=JOINTS))
    assert err.value.errors == [
        "the wrist's target 34.4 deg is outside the patient's joint-angle window for channel 3 "
        "-30.0 to 30.0 deg"
    ]


def test_a_trial_stops_when_the_wrist_leaves_its_window_and_is_stored_aborted(demo):
    from dataclasses import replace

    from fesapp.session.setup import SessionConfig, build_session

    store, actor, patient_id = demo
    runner = build_session(store, actor, patient_id, SessionConfig(joints=JOINTS))
    try:
        assert runner.calibrate().status == "complete"  # the voluntary trial: wrist to 10 deg
        runner.confirm_map("the test", "the configured map of every channel")
        # the supervisor of limits whose wrist window ends at 20 deg (a session with them is
        # refused at the start, as above: here they reach the trial loop itself)
        channels = tuple(
            replace(c, angle_min_rad=R(-30), angle_max_rad=R(20)) if c.channel == 3 else c
            for c in runner.limits.channels
        )
        runner.limits = replace(runner.limits, channels=channels)
        runner.supervisor = runner._supervisor_for(runner.map)
        summary = runner.run_trial()
        assert summary.status == "aborted" and summary.abort_kind == "angle-out-of-range"
        assert summary.abort_detail.startswith("wrist angle 0.3")
        assert summary.abort_detail.endswith(
            "rad outside the wrist window [-0.524, 0.349] rad (channel 3)"
        )
        assert 0 < summary.samples < 400
        with store.unit_of_work(actor) as repo:
            trial = repo.list_trials(runner.recorder.session_id)[-1]
            assert trial.status == "aborted"
            assert "wrist window" in trial.abort_reason
            angles = trial.signal("angle")
            assert angles.shape[1] == 3 and angles[:, 0].max() < R(149)  # the shoulder was fine
    finally:
        runner.end()
        runner.close()
