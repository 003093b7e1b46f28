"""A multi-joint session's joints: which joints, on which channels, and their controller.

Issue 25: 2 or 3 joints (anterior deltoid -> shoulder flexion, triceps -> elbow extension,
wrist extensors -> wrist extension), each on a stimulator channel (`joint_channels`): the
channel whose limits name the joint (`ChannelLimit.joint`), else the joint's place in the order
given (joint j on channel j + 1), so a channel's angle window holds the joint it was set for
whatever order the therapist types. The
catalogue of joints (muscle, reach target, the mock patient's dynamics and muscle delay, the
candidate grid) is the built-in reach3 scenario (`fesapp/scenarios/reach3.json`), so a mock
session runs what `fesapp simulate --scenario reach3.json` validates; the controller is
`fesapp.control.multijoint.engine.MultiJointEngine` (one single-joint engine per joint and the
decoupling, docs/control.md "Several joints").

Each joint's angle comes from its sensor: a CiA 406 encoder ("encoder", the default) or two
Xsens MTi IMUs on the segments the joint links ("imu": docs/imu.md; the shoulder's proximal
segment is the trunk), written `shoulder:imu,elbow,wrist:imu` (`parse_joint_sensors`); a
session with an IMU joint zeroes the rest pose after connect, before the voluntary trial.

Built so far: mock sessions, any mix of encoder and IMU joints, on the simulated clock and on
the real clock with the loop and the drivers in the real-time process and the emulated devices
(encoders behind SLCAN ptys, each segment's MTi on a pty) and the arm in the mock world, as
single-joint sessions; the per-channel stimulation ramp, and from the ramps the arm's gravity
coupling (fesapp.control.multijoint.coupling_fit; the mock world's own coupling is not given to
the controller); the TUI. Not yet: the inertia coupling, IMU joints on a hardware rig.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from fesapp.control.config import with_options
from fesapp.control.multijoint.arm import CoupledArm
from fesapp.control.multijoint.engine import MultiJointEngine
from fesapp.control.multijoint.scenario import MultiScenario, load_multi_scenario
from fesapp.store.limits import SafetyLimits

MIN_JOINTS, MAX_JOINTS = 2, 3
CATALOGUE_SCENARIO = "reach3"
SENSORS = ("encoder", "imu")  # a joint's angle sensor (the first: the default)


@dataclass(frozen=True)
class JointSpec:
    """One joint of the session and the channel whose muscle moves it."""

    joint: str  # "shoulder" | "elbow" | "wrist"
    channel: int  # the stimulator channel (1-based)
    muscle: str
    target_rad: float  # the reach's motion kernel r~_j
    sensor: str = "encoder"  # one of SENSORS

    def as_dict(self) -> dict[str, Any]:
        return {
            "joint": self.joint,
            "channel": self.channel,
            "muscle": self.muscle,
            "target_rad": self.target_rad,
            "sensor": self.sensor,
        }


def catalogue() -> dict[str, dict[str, Any]]:
    """The joints a session may use, by name, as the reach3 scenario describes them."""
    from fesapp.scenarios import builtin_data

    return {j["name"]: j for j in builtin_data(CATALOGUE_SCENARIO)["joints"]}


def parse_joints(text: str | Sequence[str]) -> tuple[str, ...]:
    """'shoulder,elbow,wrist' -> the joint names, checked (a clear error for each problem)."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    known = catalogue()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(
            f"unknown joint {unknown[0]!r}: the joints are {', '.join(known)} (comma-separated)"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"a joint is given twice: {','.join(names)}")
    if not MIN_JOINTS <= len(names) <= MAX_JOINTS:
        raise ValueError(
            f"a multi-joint session has {MIN_JOINTS} or {MAX_JOINTS} joints, got {len(names)}"
        )
    return tuple(names)


def parse_joint_sensors(text: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """'shoulder:imu,elbow,wrist:imu' -> the joint names and each joint's sensor (after a
    colon; "encoder" when none is given), checked as `parse_joints` checks the names."""
    names, sensors = [], []
    for part in text.split(","):
        name, _, sensor = part.partition(":")
        sensor = sensor.strip() or SENSORS[0]
        if sensor not in SENSORS:
            raise ValueError(
                f"unknown sensor {sensor!r} for the {name.strip()}: a joint's sensor is "
                f"{' or '.join(SENSORS)} (e.g. elbow:imu; none given: encoder)"
            )
        names.append(name)
        sensors.append(sensor)
    return parse_joints(names), tuple(sensors)


def check_sensors(names: Sequence[str], sensors: Sequence[str]) -> tuple[str, ...]:
    """One known sensor per joint (empty: every joint on an encoder)."""
    sensors = tuple(sensors) or (SENSORS[0],) * len(names)
    if len(sensors) != len(names):
        raise ValueError(f"{len(sensors)} sensors for {len(names)} joints: one per joint")
    unknown = [s for s in sensors if s not in SENSORS]
    if unknown:
        raise ValueError(f"unknown sensor {unknown[0]!r}: one of {', '.join(SENSORS)}")
    return sensors


class JointChannelError(ValueError):
    """The patient's limits bind a channel to another joint than the session puts on it.
    `errors`: one sentence each (the session is refused: SessionConfigError)."""

    def __init__(self, errors: list[str]) -> None:
        self.errors = list(errors)
        super().__init__("; ".join(self.errors))


def joint_channels(names: Sequence[str], limits: SafetyLimits) -> tuple[int, ...]:
    """Each joint's stimulator channel: the channel whose limits name the joint
    (`ChannelLimit.joint`), else its place in `names` (joint j on channel j + 1, as before
    channels named joints). JointChannelError, naming the channel and the joints, when a
    joint's channel names another joint, when two joints land on one channel, or when a joint
    lands on a channel with an angle window of its own that names no joint (whose window is
    it?). A channel without limits is the session's to refuse (it may not stimulate)."""
    chosen = [limits.channel_of(n) or j + 1 for j, n in enumerate(names)]
    by_channel = {c.channel: c for c in limits.channels}
    errors = []
    for j, (name, channel) in enumerate(zip(names, chosen, strict=True)):
        others = [names[i] for i, c in enumerate(chosen) if c == channel and i != j]
        if others and j > chosen.index(channel):
            continue  # said once, at the first of them
        if others:
            errors.append(
                f"the {name} and the {' and the '.join(others)} both land on channel {channel}: "
                f"an admin names each joint's channel in the patient's limits"
            )
            continue
        limit = by_channel.get(channel)
        if limit is None:
            continue
        if limit.joint is not None and limit.joint != name:
            what = "angle window is" if limit.has_window else "limits are"
            errors.append(
                f"channel {channel}'s {what} set for the {limit.joint}; this session puts the "
                f"{name} on it: an admin names the {name}'s channel in the patient's limits"
            )
        elif limit.joint is None and limit.has_window:
            errors.append(
                f"channel {channel} has an angle window of its own but names no joint, and this "
                f"session puts the {name} on it: an admin names the joint that window is for "
                f"in the patient's limits"
            )
    if errors:
        raise JointChannelError(errors)
    return tuple(chosen)


def joint_specs(
    names: Sequence[str],
    channels: Sequence[int] | None = None,
    sensors: Sequence[str] = (),
    limits: SafetyLimits | None = None,
) -> tuple[JointSpec, ...]:
    """Each joint on the channel `channels` gives it, else (with `limits`) on the channel the
    patient's limits choose (`joint_channels`: JointChannelError when they forbid it), else
    joint j on channel j + 1; `sensors[j]` its sensor (default: every joint on an encoder)."""
    known = catalogue()
    if channels is None and limits is not None:
        channels = joint_channels(names, limits)
    channels = list(channels or range(1, len(names) + 1))
    if len(channels) != len(names) or len(set(channels)) != len(channels):
        raise ValueError(f"one distinct channel per joint, got {channels} for {list(names)}")
    kinds = check_sensors(names, sensors)
    return tuple(
        JointSpec(n, int(ch), known[n]["muscle"], float(known[n]["kernel"]), kind)
        for n, ch, kind in zip(names, channels, kinds, strict=True)
    )


def joints_scenario(names: Sequence[str], muscle_delay_ms: float | None = None) -> MultiScenario:
    """The reach3 scenario reduced to `names` (in that order); the muscles' delay set to
    `muscle_delay_ms` for every joint when given (else each joint's own)."""
    from fesapp.scenarios import builtin_data

    data = builtin_data(CATALOGUE_SCENARIO)
    known = {j["name"]: j for j in data["joints"]}
    joints = []
    for n in names:
        j = dict(known[n])
        if muscle_delay_ms is not None:
            j["input_delay_ms"] = float(muscle_delay_ms)
        joints.append(j)
    return load_multi_scenario({**data, "joints": joints})


def joints_engine(ms: MultiScenario, options: dict[str, Any]) -> MultiJointEngine:
    """One engine per joint with the mode's options (the same for every joint). No coupling
    model: a session calibrates it from its ramps (`SessionRunner` after the last joint's
    ramp, `MultiJointEngine.calibrate_coupling`), as a rig must; the mock world's own coupling
    (the scenario's) is not given to the controller. Until then each joint's k is flagged
    uncertain (it holds the other joints' pull)."""
    banks = ms.banks()
    configs = [with_options(j.scenario.config, **options) for j in ms.joints]
    return MultiJointEngine(list(zip(banks, configs, strict=True)), uncoupled_k_uncertain=True)


def window_problems(specs: Sequence[JointSpec], limits: SafetyLimits) -> list[str]:
    """Each joint's reach must lie inside its own angle window: its channel's (the channel
    `joint_channels` chose, naming the joint when it has a window), else the patient's
    (`SafetyLimits.angle_window`)."""
    problems = []
    for s in specs:
        lo, hi = limits.angle_window(s.channel)
        if not lo < s.target_rad < hi:
            whose = "" if (lo, hi) == limits.angle_window() else f" for channel {s.channel}"
            problems.append(
                f"the {s.joint}'s target {math.degrees(s.target_rad):.1f} deg is outside the "
                f"patient's joint-angle window{whose} {math.degrees(lo):.1f} to "
                f"{math.degrees(hi):.1f} deg"
            )
    return problems


def mock_arm(ms: MultiScenario) -> CoupledArm:
    return ms.arm()
