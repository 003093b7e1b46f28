"""The real-time process's side of the mock world (`fesapp.session.world.process`).

`open_world_rig` starts the world process and opens the REAL drivers on its two ptys: the
stimulator's serial driver (RehaStim2 or P24) and `CanEncoder` through python-can's slcan
interface; `open_world_joints_rig` the same for a multi-joint world, with one CanEncoder per
encoder joint's pty and one XsensImu per MTi pty (pyserial, polled) paired into an
`ImuJointSensor` per IMU joint, read as one `drivers.joints.JointSensors` (both through
`_open_drivers` and `_world_rig`). The rig they return looks like an
in-process mock rig to the code that injects faults and reads the wire (`rig.emulator`,
`rig.encoder_emulator`, `rig.arm_plant`): those are proxies whose calls become commands to the
world. Fault injections are sent without waiting for an
answer (the loop never blocks on the world); everything else waits for its reply.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from drivers.base import MonotonicClock
from fesapp.session.realtime.child_start import usable_std_streams
from fesapp.session.rigs.local import LocalRig, MockArmSettings
from fesapp.session.world.process import WorldCall, WorldReady, WorldReply, WorldSpec

START_TIMEOUT_S = 60.0  # interpreter start + imports on a loaded machine
CALL_TIMEOUT_S = 10.0


class MockWorldError(RuntimeError):
    """The mock world refused a command, did not start, or is gone."""


class MockWorld:
    """The world process and its command channel (one caller at a time)."""

    def __init__(
        self,
        patient: Any,
        settings: MockArmSettings,
        device: str = "rehastim2",
        joints: tuple[str, ...] = (),
        sensors: tuple[str, ...] = (),
    ) -> None:
        ours, theirs = socket.socketpair()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        with usable_std_streams():  # as for the real-time process: the start uses no UI stream
            self.process = subprocess.Popen(
                [sys.executable, "-m", "fesapp.session.world.process", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
                env=env,
            )
        theirs.close()  # only the world holds its end: our death ends its reads
        self._conn = Connection(ours.detach())
        self._lock = threading.Lock()
        self._seq = itertools.count(1)
        self._conn.send(
            WorldSpec(patient, settings, device, os.getpid(), tuple(joints), tuple(sensors))
        )
        if not self._conn.poll(START_TIMEOUT_S):
            self.kill()
            raise MockWorldError("the mock world did not start in time")
        first = self._conn.recv()
        if isinstance(first, WorldReply):
            self.kill()
            raise MockWorldError(f"the mock world did not start: {first.error}")
        assert isinstance(first, WorldReady)
        self.ready: WorldReady = first
        self.closed = False

    @property
    def pid(self) -> int:
        return self.process.pid

    def call(self, method: str, *args: Any, timeout: float = CALL_TIMEOUT_S) -> Any:
        with self._lock:
            seq = next(self._seq)
            try:
                self._conn.send(WorldCall(seq, method, args))
                while True:
                    if not self._conn.poll(timeout):
                        raise MockWorldError(f"the mock world did not answer {method} in time")
                    reply = self._conn.recv()
                    if reply.seq == seq:
                        break
            except (OSError, EOFError) as exc:
                raise MockWorldError(f"the mock world is gone ({exc})") from None
        if reply.error is not None:
            raise MockWorldError(f"mock world {method}: {reply.error}")
        return reply.value

    def send(self, method: str, *args: Any) -> None:
        """A command without an answer (fault injection inside a sample)."""
        with self._lock:
            try:
                self._conn.send(WorldCall(next(self._seq), method, args, reply=False))
            except (OSError, EOFError) as exc:
                raise MockWorldError(f"the mock world is gone ({exc})") from None

    def close(self, timeout: float = 5.0) -> None:
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(OSError, EOFError):
            self._conn.send(None)
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
        self._conn.close()

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.process.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(5.0)


class EmulatorProxy:
    """`rig.emulator` of a world rig: the stimulator emulator in the world process."""

    def __init__(self, world: MockWorld, name: str) -> None:
        self.world, self.name = world, name
        self._final: list | None = None  # the record, kept when the world closes

    def inject_stimulation_error(self) -> None:
        self.world.send("stimulation_error")

    def disconnect(self) -> None:
        self.world.send("unplug_stimulator")

    def received(self, command: int | None = None, since: float = float("-inf")) -> list:
        if self._final is not None:
            return [
                e
                for e in self._final
                if e.time >= since and (command is None or e.command == command)
            ]
        return self.world.call("received", command, since)

    @property
    def stimulating(self) -> bool:
        return bool(self.world.call("stimulating"))

    def figures(self) -> dict[str, Any]:
        """The emulator's counts for `fesapp bench realtime` (latency, overwritten updates,
        wrong-mode answers, watchdog expiries)."""
        return self.world.call("figures")

    def keep_record(self) -> None:
        """Before the world closes: its record stays readable here (the wire log)."""
        with contextlib.suppress(MockWorldError):
            self._final = self.world.call("received", None, float("-inf"))


class EncoderProxy:
    def __init__(self, world: MockWorld) -> None:
        self.world = world

    def dropout(self, duration_s: float) -> None:
        self.world.send("encoder_dropout", duration_s)

    def close(self) -> None:
        """Closed with the world."""


class ArmPlantProxy:
    """`rig.arm_plant`: setting `offset_rad` moves the arm's reported angle in the world."""

    def __init__(self, world: MockWorld) -> None:
        self.world = world
        self._offset = 0.0

    @property
    def offset_rad(self) -> float:
        return self._offset

    @offset_rad.setter
    def offset_rad(self, value: float) -> None:
        self._offset = float(value)
        self.world.send("arm_offset", self._offset)


@dataclass
class WorldRig(LocalRig):
    """A mock rig whose devices run in the mock-world process (real clock only)."""

    world: MockWorld | None = None

    def world_tick(self, now: float, *, move_arm: bool = True) -> None:
        """The world runs on the real clock by itself."""

    def begin_movement(self, trial: int, rest: bool = False) -> None:
        assert self.world is not None
        self.world.call("begin_movement", trial, rest)
        if isinstance(self.arm_plant, ArmPlantProxy):
            self.arm_plant._offset = 0.0

    def start_world(self, period_s: float) -> None:
        assert self.world is not None
        self.world.call("start_world", period_s)

    def hold_rest(self) -> None:
        """The world's arm brought to the rest pose and held there, relaxed (the zeroing)."""
        assert self.world is not None
        self.world.call("hold_rest")

    def arm_angles(self, since: float = float("-inf")) -> list[tuple[float, tuple[float, ...]]]:
        """The world's truth: (time, every joint's angle) at each tick of its arm."""
        assert self.world is not None
        return self.world.call("arm_angles", since)

    def close(self) -> None:
        errors = self.close_devices()
        if isinstance(self.emulator, EmulatorProxy):
            self.emulator.keep_record()
        if self.world is not None:
            self.world.close()
        if errors:
            raise errors[0]


def open_world_rig(
    patient: Any, settings: MockArmSettings | None = None, device: str = "rehastim2"
) -> WorldRig:
    """Start the mock world and open the real drivers on its ptys. Not yet connected."""
    s = settings or MockArmSettings()
    world = MockWorld(patient, s, device)
    ready = world.ready
    stimulator, (sensor,), clock = _open_drivers(world, device, [(s.node_id, ready.encoder_path)])
    return _world_rig(
        world, stimulator, sensor, clock, device,
        {"can": f"slcan:{ready.encoder_path}", "node_id": s.node_id},
    )  # fmt: skip


def open_world_joints_rig(
    arm: Any,
    joints: tuple[str, ...],
    settings: MockArmSettings,
    device: str = "rehastim2",
    sensors: tuple[str, ...] = (),
) -> WorldRig:
    """A multi-joint mock world (`arm`: the CoupledArm, joint j on `settings.channels[j]`) and
    the real drivers on its ptys: the stimulator's, one CanEncoder per encoder joint (node id
    j + 1), and for the IMU joints (`sensors[j]` "imu") one XsensImu per segment's MTi, each
    pair an ImuJointSensor (its joint model from the mounting the world's MTi have, known:
    `rigs.local.IMU_MOUNTINGS`), all polled (no receive thread per device competing with the
    loop), read as one JointSensors. Not yet connected."""
    from drivers.joints import JointSensors
    from drivers.xsens.driver import XsensImu
    from fesapp.session.rigs.local import imu_joint_sensor, imu_mountings, joints_described

    kinds = tuple(sensors) or ("encoder",) * len(joints)
    if len(settings.channels) != len(joints) or len(kinds) != len(joints):
        raise ValueError(f"{len(settings.channels)} channels and {len(kinds)} sensors for "
                         f"{len(joints)} joints")  # fmt: skip
    world = MockWorld(arm, settings, device, joints, kinds)
    ready = world.ready
    encoder_joints = [j for j, k in zip(joints, kinds, strict=True) if k == "encoder"]
    paths = dict(zip(encoder_joints, ready.encoder_paths, strict=True))
    nodes = {j: joints.index(j) + 1 for j in encoder_joints}
    stimulator, encoders, clock = _open_drivers(
        world, device, [(nodes[j], paths[j]) for j in encoder_joints]
    )
    imus = {seg: XsensImu(path, name=f"imu {seg}", clock=clock, threaded=False)
            for seg, path in ready.imu_paths.items()}  # fmt: skip
    by_joint = dict(zip(encoder_joints, encoders, strict=True))
    mountings = imu_mountings()
    parts = [by_joint[j] if k == "encoder" else imu_joint_sensor(j, imus, mountings)
             for j, k in zip(joints, kinds, strict=True)]  # fmt: skip
    described = joints_described(
        joints, settings.channels, kinds, {j: f"slcan:{p}" for j, p in paths.items()}, nodes,
        ready.imu_paths,
    )  # fmt: skip
    return _world_rig(
        world, stimulator, JointSensors(joints, parts), clock, device, {"joints": described}
    )


def _open_drivers(
    world: MockWorld, device: str, encoders: list[tuple[int, str]]
) -> tuple[Any, list[Any], MonotonicClock]:
    """The real drivers on the world's ptys: the stimulator's serial driver, and a polled
    CanEncoder (python-can slcan) for each (node id, pty) of `encoders`. On a failure whatever
    was opened is closed, and the world too."""
    from drivers.can_encoder import CanEncoder
    from fesapp.session.rigs.devices import device as stimulator_device

    clock = MonotonicClock()
    opened: list[Any] = []
    try:
        opened.append(stimulator_device(device).open(world.ready.stimulator_path, clock))
        for node, path in encoders:
            opened.append(
                CanEncoder(node, interface="slcan", channel=path, clock=clock, threaded=False)
            )
    except BaseException:
        for driver in reversed(opened):
            with contextlib.suppress(Exception):
                driver.close()
        world.close()
        raise
    return opened[0], opened[1:], clock


def _world_rig(
    world: MockWorld,
    stimulator: Any,
    sensor: Any,
    clock: MonotonicClock,
    device: str,
    sensors_described: dict[str, Any],
) -> WorldRig:
    """The rig of a started world and its drivers, with the proxies fault injection and the
    wire read through; `sensors_described`: the description's entries for its sensors."""
    ready = world.ready
    return WorldRig(
        stimulator,
        sensor,
        clock,
        "mock",
        EmulatorProxy(world, f"world-{world.pid}"),
        EncoderProxy(world),
        None,
        None,
        ArmPlantProxy(world),
        device=device,
        description={
            "kind": "mock",
            "device": device,
            "stimulator": ready.stimulator_path,
            **sensors_described,
            "recruitment": ready.description.get("recruitment"),
            "mock_devices": "own process (mock world)",
            "mock_world": ready.description,
        },
        world=world,
    )
