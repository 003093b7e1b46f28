"""A multi-joint session puts each joint on the channel whose limits name it (`ChannelLimit.joint`),
else on its place in the order typed (joint j on channel j + 1), so a channel's angle window holds
the joint it was set for whatever the order of --joints. Refused, one sentence each: a joint on a
channel named for another joint, two joints on one channel, a joint on a channel with a window
of its own naming no joint; the single-joint session (the elbow) on a channel named for another
joint. On the demo patient (1 elbow, 2 shoulder, 3 wrist) `elbow,wrist` is on 1 and 3 and the
wrist held to the wrist's window; the mock arm's wrist moves with channel 3."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from fesapp.session.joints import JointChannelError, joint_channels, joint_specs
from fesapp.store.limits import ChannelLimit, SafetyLimits

R = math.radians


def limits(*channels: ChannelLimit) -> SafetyLimits:
    return SafetyLimits(
        channels=channels,
        max_frequency_hz=40.0,
        max_pulse_width_step_us=80,
        angle_min_rad=-0.35,
        angle_max_rad=2.6,
        max_trial_s=10.0,
        max_session_s=3600.0,
    )


def ch(n: int, joint: str | None = None, window: tuple[float, float] | None = None):
    lo, hi = (R(window[0]), R(window[1])) if window else (None, None)
    return ChannelLimit(n, 40, 400, lo, hi, joint)


DEMO_LIKE = limits(ch(1, "elbow", (-10, 145)), ch(2, "shoulder", (-10, 150)),
                   ch(3, "wrist", (-30, 70)))  # fmt: skip


def test_a_joint_goes_on_the_channel_naming_it_whatever_the_order_typed():
    assert joint_channels(("elbow", "wrist"), DEMO_LIKE) == (1, 3)
    assert joint_channels(("wrist", "elbow"), DEMO_LIKE) == (3, 1)
    assert joint_channels(("shoulder", "elbow", "wrist"), DEMO_LIKE) == (2, 1, 3)
    specs = joint_specs(("elbow", "wrist"), limits=DEMO_LIKE)
    assert [(s.joint, s.channel, s.muscle) for s in specs] == [
        ("elbow", 1, "triceps"), ("wrist", 3, "wrist extensors")
    ]  # fmt: skip
    assert DEMO_LIKE.angle_window(specs[1].channel) == (R(-30), R(70))  # the wrist's own


def test_a_joint_no_channel_names_keeps_its_place():
    plain = limits(ch(1), ch(2), ch(3))
    assert joint_channels(("elbow", "wrist"), plain) == (1, 2)  # as before 0011
    assert joint_specs(("elbow", "wrist")) == joint_specs(("elbow", "wrist"), limits=plain)
    # one named, the other in its place; a channel without a window and no name is fine
    assert joint_channels(("shoulder", "wrist"), limits(ch(1), ch(2), ch(3, "wrist"))) == (1, 3)
    assert joint_channels(("elbow", "wrist"), limits(ch(1), ch(3))) == (1, 2)  # 2: no limits


def _refused(names, lim) -> list[str]:
    with pytest.raises(JointChannelError) as err:
        joint_channels(names, lim)
    return err.value.errors


def test_a_joint_on_a_channel_named_for_another_is_refused():
    lim = limits(ch(1, "elbow", (-10, 145)), ch(2), ch(3))
    assert _refused(("wrist", "shoulder"), lim) == [
        "channel 1's angle window is set for the elbow; this session puts the wrist on it: an "
        "admin names the wrist's channel in the patient's limits"
    ]
    named_only = limits(ch(1), ch(2, "shoulder"), ch(3))  # named, no window: its limits
    assert _refused(("elbow", "wrist"), named_only) == [
        "channel 2's limits are set for the shoulder; this session puts the wrist on it: an "
        "admin names the wrist's channel in the patient's limits"
    ]


def test_two_joints_on_one_channel_are_refused_once():
    lim = limits(ch(1), ch(2, "shoulder"), ch(3))
    assert _refused(("shoulder", "elbow"), lim) == [
        "the shoulder and the elbow both land on channel 2: an admin names each joint's channel "
        "in the patient's limits"
    ]


def test_a_window_naming_no_joint_is_refused_in_a_multi_joint_session():
    # the limits of 0010: channel 2's window written for the elbow, the wrist typed second
    lim = limits(ch(1, window=(-10, 150)), ch(2, window=(-10, 145)), ch(3, window=(-30, 70)))
    assert _refused(("elbow", "wrist"), lim) == [
        f"channel {n} has an angle window of its own but names no joint, and this session puts "
        f"the {j} on it: an admin names the joint that window is for in the patient's limits"
        for n, j in ((1, "elbow"), (2, "wrist"))
    ]


# --- sessions on the demo patient (mock rig, simulated clock) -------------------------------


def _set_limits(demo, change) -> None:
    from fesapp.store.patients import limits_of

    store, actor, patient_id = demo
    with store.unit_of_work(actor) as repo:
        lim = limits_of(repo.current_limits(patient_id))
        repo.set_limits(patient_id, replace(lim, channels=change(lim.channels)))


def _refusal(demo, **config) -> list[str]:
    from fesapp.session.setup import SessionConfig, SessionConfigError, build_session

    store, actor, patient_id = demo
    with pytest.raises(SessionConfigError) as err:
        build_session(store, actor, patient_id, SessionConfig(**config))
    return err.value.errors


def test_the_session_refuses_what_the_channels_forbid(demo):
    # channel 3 keeps its window, its name cleared: whose window is it?
    _set_limits(demo, lambda cs: tuple(replace(c, joint=None) if c.channel == 3 else c
                                       for c in cs))  # fmt: skip
    (error,) = _refusal(demo, joints=("elbow", "shoulder", "wrist"))
    assert error.startswith("channel 3 has an angle window of its own but names no joint")
    # the single-joint session (the elbow) on a channel named for the shoulder
    assert _refusal(demo, channel=2) == [
        "channel 2's limits are set for the shoulder; the single-joint session puts the elbow "
        "on it: an admin names the elbow's channel in the patient's limits, or the session uses "
        "the elbow's channel"
    ]


def test_a_single_joint_session_off_the_elbows_named_channel_is_refused(demo):
    # channel 2 unnamed, the elbow named on channel 1: channel 2 is not the elbow's
    _set_limits(demo, lambda cs: tuple(replace(c, joint=None) if c.channel == 2 else c
                                       for c in cs))  # fmt: skip
    assert _refusal(demo, channel=2) == [
        "the patient's limits name channel 1 for the elbow; the single-joint session "
        "stimulates channel 2: the session uses channel 1, or an admin names the elbow's "
        "channel in the patient's limits"
    ]


def test_a_single_joint_session_on_an_unnamed_window_keeps_it_as_the_elbows(demo, make_runner):
    _set_limits(demo, lambda cs: tuple(replace(c, joint=None) for c in cs))
    runner = make_runner(target_rad=R(100))
    assert runner.supervisor._windows[0] == (runner.limits.angle_window(1), True)


def test_elbow_wrist_puts_the_wrist_on_its_channel_and_holds_it_to_its_window(demo):
    from fesapp.session.setup import SessionConfig, build_session

    store, actor, patient_id = demo
    runner = build_session(store, actor, patient_id, SessionConfig(joints=("elbow", "wrist")))
    try:
        assert [(j.joint, j.channel) for j in runner.joints] == [("elbow", 1), ("wrist", 3)]
        assert [c.channel for c in runner.map.channels] == [1, 3]
        assert {j: d["channel"] for j, d in runner.rig.description["joints"].items()} == {
            "elbow": 1, "wrist": 3
        }  # fmt: skip
        with store.unit_of_work(actor) as repo:
            config = repo.get_session(runner.recorder.session_id).config
        assert config["stimulation"]["channels"] == [1, 3]
        assert [(j["joint"], j["channel"]) for j in config["joints"]] == [
            ("elbow", 1), ("wrist", 3)
        ]  # fmt: skip
        assert runner.calibrate().status == "complete"
        # the mock arm's wrist moves with channel 3 (the ramp watches the wrist's angle)
        ramp = runner.calibrate_ramp(joint=1)
        assert ramp.status == "complete" and ramp.target_us is not None
        assert runner.calibrate_ramp(joint=0).status == "complete"
        # the wrist's window, narrowed to 20 deg in the supervisor (a session with such limits
        # is refused at the start: the reach is 34 deg), stops the wrist; the elbow's 145 deg
        # would not have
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
    finally:
        runner.end()
        runner.close()
