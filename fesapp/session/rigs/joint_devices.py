"""The emulated devices of a multi-joint mock rig, wherever they run (issue 25).

One stimulator emulator with a channel per joint (joint j on `settings.channels[j]`), one CiA 406
encoder emulator per joint, node id j + 1, each on a python-can virtual bus of its own, and the
virtual arm that drives the coupled arm (fesapp.control.multijoint.arm.CoupledArm) from what the
emulator delivers and writes each joint's angle into its encoder. The mock world builds them in
its own process (fesapp.session.world.process) and puts an emulated SLCAN adapter in front of
each bus; an in-process rig (fesapp.session.rigs.local.open_multi_mock_rig) opens a CanEncoder
on each bus directly, and may give some joints an IMU instead of an encoder (`sensors`; their
angle goes to the segment pose the emulated MTi report, `also_moves`).

One bus per joint, not one bus with node ids 1..o: the polled CanEncoder (threaded=False) drains
its bus's whole receive queue into its own canopen network at each `latest()`, so two drivers
on one bus would take each other's TPDOs, and one SLCAN adapter's pty has one host. The node ids
stay distinct anyway, so the joints' frames could share a bus once a driver demultiplexes.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from drivers.base import Clock
from fesapp.session.rigs.mock_arm import MockArmSettings, _ArmPlant


@dataclass
class JointDevices:
    """A multi-joint mock rig's emulated world: the k-th encoder joint `encoder_joints[k]` has
    its encoder emulator `encoders[k]` (node `node_ids[k]`: the joint's index + 1) on the
    virtual bus `buses[k]`, moved by the virtual arm `arm`. Every joint is an encoder joint
    unless `joint_mock_devices` was given other sensors."""

    name: str  # the stimulator emulator's (its mock URL's) name
    emulator: Any
    joints: tuple[str, ...]
    channels: tuple[int, ...]
    buses: tuple[str, ...]
    node_ids: tuple[int, ...]
    encoders: tuple[Any, ...]  # EncoderEmulator, one per encoder joint
    arm: Any  # drivers.mock.arm.VirtualArm
    plant: _ArmPlant  # offset_rad: the fault injection's, added to every joint's angle
    encoder_joints: tuple[str, ...] | None = None  # the joints the encoders measure (None: all)

    def __post_init__(self) -> None:
        if self.encoder_joints is None:
            self.encoder_joints = self.joints

    @property
    def encoder_emulator(self) -> JointEncoders:
        return JointEncoders(self.encoders)


def joint_mock_devices(
    arm: Any,
    joints: Sequence[str],
    settings: MockArmSettings,
    clock: Clock,
    device: str = "rehastim2",
    *,
    name: str | None = None,
    emulator: Any = None,
    sensors: Sequence[str] | None = None,
    also_moves: Callable[[str], Any] | None = None,
) -> JointDevices:
    """The devices for the coupled arm `arm` (one channel per joint). `emulator`: a stimulator
    emulator made by the caller (else one of `device`, registered under `name` for its mock
    URL). The muscles' electromechanical delays are the arm's own, per channel (its phases'
    delays): give `settings.delay_ms=0` so the virtual arm adds none. `sensors[j]`: joint j's
    sensor, "encoder" (the default) or another (an IMU the caller emulates: no encoder);
    `also_moves(joint)`: a second target of the joint's angle each tick (the IMUs' segment
    pose), beside its encoder."""
    from drivers.mock.arm import AngleFanout, RecruitmentCurve, VirtualArm
    from drivers.mock.encoder import EncoderEmulator, unique_channel
    from fesapp.session.rigs.devices import device as stimulator_device

    joints = tuple(joints)
    s = settings
    if len(s.channels) != len(joints):
        raise ValueError(f"{len(s.channels)} channels for {len(joints)} joints: one per joint")
    kinds = tuple(sensors) if sensors else ("encoder",) * len(joints)
    if len(kinds) != len(joints):
        raise ValueError(f"{len(kinds)} sensors for {len(joints)} joints: one per joint")
    name = name or getattr(emulator, "name", None) or f"rig-{uuid.uuid4().hex[:10]}"
    if emulator is None:
        emulator = stimulator_device(device).create_emulator(name, clock)
    encoder_joints = tuple(j for j, k in zip(joints, kinds, strict=True) if k == "encoder")
    buses = tuple(unique_channel() for _ in encoder_joints)
    node_ids = tuple(joints.index(j) + 1 for j in encoder_joints)
    encoders = tuple(
        EncoderEmulator(bus, node, clock=clock, noise_counts=s.encoder_noise_counts)
        for node, bus in zip(node_ids, buses, strict=True)
    )
    by_joint = dict(zip(encoder_joints, encoders, strict=True))
    targets: list[Any] = []  # what each joint's angle moves, tick by tick
    for j in joints:
        moved = [by_joint[j]] if j in by_joint else []
        if also_moves is not None:
            moved.append(also_moves(j))
        targets.append(moved[0] if len(moved) == 1 else AngleFanout(*moved))
    curve = RecruitmentCurve(s.threshold_nC, s.gain_per_nC, s.saturation_nC)

    def stimulation() -> dict:
        out = emulator.output()
        return {ch: out[ch] for ch in s.channels}

    plant = _ArmPlant(arm)
    virtual = VirtualArm(
        plant,
        stimulation,
        targets,
        channels=s.channels,
        curves=[curve] * len(s.channels),
        delay_ms=s.delay_ms,
        period_s=s.period_s,
    )
    return JointDevices(
        name, emulator, joints, tuple(s.channels), buses, node_ids, encoders, virtual, plant,
        encoder_joints,
    )  # fmt: skip


class JointEncoders:
    """Every joint's encoder emulator, addressed as a single-joint rig addresses its one (the
    reset sets every joint to rest; a sensor-dropout silences every joint)."""

    def __init__(self, encoders: Sequence[Any]) -> None:
        self.encoders = tuple(encoders)

    def poll(self, now: float) -> None:
        for e in self.encoders:
            e.poll(now)

    def set_angle(self, rad: float) -> None:
        for e in self.encoders:
            e.set_angle(rad)

    def dropout(self, seconds: float) -> None:
        for e in self.encoders:
            e.dropout(seconds)

    def close(self) -> None:
        errors = []
        for e in self.encoders:
            try:
                e.close()
            except Exception as exc:  # close the others; report the first
                errors.append(exc)
        if errors:
            raise errors[0]
