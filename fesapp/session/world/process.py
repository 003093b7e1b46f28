"""The mock world: emulated devices and the virtual arm in a process of their own (issue 11).

Real devices are outside the application: their timing does not depend on its interpreter. In
real-time mock sessions this process plays them. It hosts the stimulator emulator (RehaStim2 or
P24) on a pseudo-terminal (`PtyBridge`), the CiA 406 encoder emulator behind an emulated SLCAN
USB-CAN adapter on a second pty (`SlcanAdapter`), and the virtual arm with the simulated patient,
driven by what the emulated stimulator delivers (its `output()`, as in `open_mock_rig`) and
ticked at the control period. The real-time process opens the REAL drivers on the two ptys
(the stimulator's serial driver; `CanEncoder` through python-can's slcan interface).

A multi-joint world (`WorldSpec.joints`, issue 25) has the stimulator emulator with a channel per
joint, one encoder emulator per joint, each on its own virtual bus behind its own SLCAN adapter
on its own pty (why one bus per joint: fesapp.session.rigs.joint_devices), and the coupled arm
(fesapp.control.multijoint.arm.CoupledArm) as the patient; `WorldReady.encoder_paths` lists the
encoder joints' ptys in the joints' order. An IMU joint (`WorldSpec.sensors`) has no encoder:
the two Xsens MTi emulators of the segments it links (`fesapp.session.world.joints.ImuPtys`,
what `fesapp mock-devices --pty --joints` serves, one per segment, each on its own pty), fed by
the segment pose the arm's joint angles set each tick, mounted as the in-process rig's
(`rigs.local.IMU_MOUNTINGS`); `WorldReady.imu_paths` names their ptys by segment, and the
real-time process reads them with the real XsensImu driver.

Started by `fesapp.session.world.client.MockWorld` as `python -m fesapp.session.world.process
FD`: FD is one end of a socket pair carrying pickled messages (multiprocessing's Connection).
The parent sends a `WorldSpec`, the world answers `WorldReady` (the pty paths), then
executes `WorldCall`s one at a time (answering those that ask for a reply). It exits when its
parent dies: the channel ends (EOF) or the parent's pid changes.
"""

from __future__ import annotations

import collections
import contextlib
import gc
import os
import signal
import sys
import threading
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

PARENT_CHECK_S = 0.1
YOUNG_GC_S = 1.0
SWITCH_INTERVAL_S = 0.0005
DISCONNECT_HOLD_S = 0.5  # the injected encoder silence of `sensor-dropout` (faults.py)
ANGLES_KEPT = 6000  # the arm's ticks `arm_angles` can return (60 s at 100 Hz)


@dataclass(frozen=True)
class WorldSpec:
    patient: Any  # SimulatedPatient; a multi-joint world's CoupledArm
    arm_settings: Any  # MockArmSettings (multi-joint: `channels` one per joint, joint j on j-th)
    device: str = "rehastim2"
    parent_pid: int = 0
    joints: tuple[str, ...] = ()  # empty: the single-joint world
    sensors: tuple[str, ...] = ()  # joint j's sensor, "encoder" or "imu"; empty: encoders


@dataclass(frozen=True)
class WorldReady:
    stimulator_path: str
    encoder_path: str  # the first joint's (the only one of a single-joint world)
    pid: int
    description: dict[str, Any] = field(default_factory=dict)
    encoder_paths: tuple[str, ...] = ()  # every encoder joint's SLCAN pty, in the joints' order
    imu_paths: dict[str, str] = field(default_factory=dict)  # segment -> its MTi's pty


@dataclass(frozen=True)
class WorldCall:
    seq: int
    method: str
    args: tuple = ()
    reply: bool = True


@dataclass(frozen=True)
class WorldReply:
    seq: int
    value: Any = None
    error: str | None = None


class World:
    """The devices and the arm; every public method is a command of the channel."""

    def __init__(self, spec: WorldSpec, emulator: Any = None) -> None:
        from drivers.base import MonotonicClock
        from drivers.mock.pty_bridge import PtyBridge
        from drivers.mock.slcan import SlcanAdapter
        from fesapp.session.rigs.local import MockArmSettings, mock_devices

        self.spec = spec
        self.clock = MonotonicClock()
        self.settings = spec.arm_settings or MockArmSettings()
        self.parts: Any
        self.imus: Any = None  # ImuPtys of a multi-joint world
        if spec.joints:
            self.parts = self._joint_devices(spec, emulator)
            buses = self.parts.buses
        else:
            self.parts = mock_devices(
                spec.patient, self.settings, self.clock, spec.device, emulator=emulator
            )
            buses = (self.parts.channel,)
            self.encoders = self.parts.encoder_emulator
        self.bridge = PtyBridge(self.parts.emulator)
        self.adapters = [SlcanAdapter(bus) for bus in buses]
        self.stimulator_path = self.bridge.start()
        self.encoder_paths = tuple(adapter.start() for adapter in self.adapters)
        self.encoder_path = self.encoder_paths[0] if self.encoder_paths else ""
        self.imu_paths = self.imus.paths if self.imus is not None else {}
        self.angles: collections.deque = collections.deque(maxlen=ANGLES_KEPT)
        self._lock = threading.Lock()  # the arm, the patient and the encoder's angle
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        self.unplugged = False
        self.tick_late_max_s = 0.0  # how late the arm's ticks came: the world's own stalls
        self.ticks_late = 0  # ticks more than a period late
        self._gc_at = 0.0
        # A device answers on time: no full collection of the growing records (measured: 26
        # and 62 ms stalls, answers late past the driver's 150 ms). What exists now is never
        # scanned; `housekeeping` collects the young objects and freezes the survivors.
        gc.collect()
        gc.freeze()
        gc.disable()

    def _joint_devices(self, spec: WorldSpec, emulator: Any) -> Any:
        """A multi-joint world's devices: the IMU joints' MTi on their ptys, the encoder
        joints' encoders, the arm moving both; `self.encoders` every joint's sensor emulators
        as one (reset to rest, silenced by a dropout)."""
        from fesapp.session.rigs.joint_devices import joint_mock_devices
        from fesapp.session.rigs.local import _Encoders, imu_mountings
        from fesapp.session.world.joints import ImuPtys

        sensors = spec.sensors or ("encoder",) * len(spec.joints)
        self.imus = ImuPtys(spec.joints, sensors, clock=self.clock, mountings=imu_mountings(),
                            first_seed=1)  # fmt: skip
        try:
            parts = joint_mock_devices(
                spec.patient, spec.joints, self.settings, self.clock, spec.device,
                emulator=emulator, sensors=sensors,
                also_moves=self.imus.pose.target if self.imus.ptys else None,
            )  # fmt: skip
        except BaseException:
            self.imus.close()
            raise
        self.encoders = _Encoders(parts.encoders, self.imus)
        return parts

    def housekeeping(self) -> None:
        """Every YOUNG_GC_S: collect what was allocated since (short), then freeze it."""
        now = self.clock.now()
        if now - self._gc_at >= YOUNG_GC_S:
            self._gc_at = now
            gc.collect(1)
            gc.freeze()

    # --- commands ---------------------------------------------------------------------------
    def begin_movement(self, trial: int, rest: bool = False) -> None:
        """The patient starts trial `trial` from rest (the arm and every encoder at 0; a
        CoupledArm's begin_trial and begin_rest reset every joint)."""
        with self._lock:
            patient = self.parts.plant.patient
            if rest:
                patient.begin_rest(trial)
            else:
                patient.begin_trial(trial)
            self.parts.plant.offset_rad = 0.0
            self.encoders.set_angle(0.0)

    def start_world(self, period_s: float) -> None:
        """The arm ticks at the control period from now on (once)."""
        if self._ticker is not None:
            return

        def run() -> None:
            nxt = self.clock.now()
            while not self._stop.is_set():
                nxt += period_s
                delay = nxt - self.clock.now()
                if delay > 0:
                    self._stop.wait(delay)
                late = self.clock.now() - nxt
                self.tick_late_max_s = max(self.tick_late_max_s, late)
                self.ticks_late += late > period_s
                if late > period_s:  # stalled (machine load): no burst of catch-up ticks
                    nxt = self.clock.now()
                with self._lock:
                    tick = self.parts.arm.tick()
                    self.angles.append((self.clock.now(), tuple(tick.angles_rad.tolist())))

        self._ticker = threading.Thread(target=run, name="mock-world-arm", daemon=True)
        self._ticker.start()

    def hold_rest(self) -> None:
        """The patient brings the arm to the rest pose and holds it there, relaxed (the IMU
        joints' rest-pose zeroing): not stimulated, it stays at rest while the arm ticks."""
        with self._lock:
            patient = self.parts.plant.patient
            patient.begin_rest(getattr(patient, "trial", 1))
            self.encoders.set_angle(0.0)

    def arm_angles(self, since: float = float("-inf")) -> list[tuple[float, tuple[float, ...]]]:
        """The truth: (time, every joint's angle [rad]) the arm set at each tick since `since`
        (the last ANGLES_KEPT ticks), on CLOCK_MONOTONIC as the other processes' clocks."""
        with self._lock:
            kept = list(self.angles)
        return [a for a in kept if a[0] >= since]

    def arm_offset(self, offset_rad: float) -> None:
        """The arm is seen `offset_rad` away from where it is (angle-out-of-range)."""
        with self._lock:
            self.parts.plant.offset_rad = float(offset_rad)

    def encoder_dropout(self, seconds: float = DISCONNECT_HOLD_S) -> None:
        self.encoders.dropout(seconds)

    def stimulation_error(self) -> None:
        self.parts.emulator.inject_stimulation_error()

    def unplug_stimulator(self) -> None:
        """The stimulator's USB cable is pulled: its port hangs up (the pty closes)."""
        self.parts.emulator.disconnect()
        self.bridge.stop()
        self.unplugged = True

    def reset(self) -> None:
        """Clear the arm's injected offset. An encoder dropout ends by itself; an unplugged
        port stays unplugged, as in the in-process mock."""
        with self._lock:
            self.parts.plant.offset_rad = 0.0

    def received(self, command: int | None = None, since: float = float("-inf")) -> list:
        """The frames the emulated stimulator received (its record entries) since `since`:
        only those are pickled to the real-time process."""
        return self.parts.emulator.received(command, since)

    def stimulating(self) -> bool:
        return bool(self.parts.emulator.stimulating)

    def figures(self) -> dict[str, Any]:
        emu = self.parts.emulator
        return {
            "latency": repr(getattr(emu, "latency", None)),
            "overwritten_updates": len(getattr(emu, "overwritten_updates", ())),
            "wrong_mode_answers": len(emu.answers(-3)) if hasattr(emu, "answers") else None,
            "watchdog_expiries": getattr(emu, "watchdog_expiries", None),
            "world_tick_late_max_ms": self.tick_late_max_s * 1e3,
            "world_ticks_late": self.ticks_late,
        }

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=1.0)
        with contextlib.suppress(Exception):
            self.bridge.stop()
        for adapter in self.adapters:
            with contextlib.suppress(Exception):
                adapter.stop()
        with contextlib.suppress(Exception):
            self.encoders.close()
        with contextlib.suppress(Exception):
            self.parts.emulator.shutdown()

    def description(self) -> dict[str, Any]:
        from fesapp.session.rigs.local import recruitment

        out: dict[str, Any] = {
            "pid": os.getpid(),
            "scheduling": _scheduling(),
            "stimulator_pty": self.stimulator_path,
            "encoder_pty": self.encoder_path,
            "recruitment": recruitment(self.settings),
        }
        if self.spec.joints:
            joints = self.parts.encoder_joints
            out["encoder_ptys"] = dict(zip(joints, self.encoder_paths, strict=True))
            if self.imu_paths:
                out["imu_ptys"] = dict(self.imu_paths)
        return out


COMMANDS = frozenset(
    {
        "begin_movement",
        "hold_rest",
        "arm_angles",
        "start_world",
        "arm_offset",
        "encoder_dropout",
        "stimulation_error",
        "unplug_stimulator",
        "reset",
        "received",
        "stimulating",
        "figures",
    }
)


def _above_the_loop() -> None:
    """Real devices have their own processors: nothing on the PC delays them. Where the OS
    granted the real-time process a real-time class (inherited here), the world's threads go
    one above its loop: their short bursts may delay the loop a little, but another task at the
    loop's priority (measured: other programs' real-time processes starting up) can no longer
    starve the devices past the stimulator's 150 ms answer limit. Normal scheduling stays.
    Checked against the world one BELOW the loop (59), `fesapp bench realtime --seconds 20
    --load 2`, one run each at load average 7-8: above (61) lateness p50 0 / p99 99 us, longest
    period 19 ms, 0 overruns, answer latency p50 25 / p99 76 ms; below (59) p50 0 / p99 823 us,
    58 ms, 21 overruns, 25 / 74 ms. Nothing for moving it below: it stays above."""
    from fesapp.session.realtime.priority import LOOP_BOOST, RT_PRIORITY

    try:
        policy = os.sched_getscheduler(0)
    except (AttributeError, OSError):
        return
    if policy not in (getattr(os, "SCHED_FIFO", -1), getattr(os, "SCHED_RR", -1)):
        return
    prio = min(RT_PRIORITY + LOOP_BOOST + 1, os.sched_get_priority_max(policy))
    for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else ["0"]:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(int(tid), policy, os.sched_param(prio))


def _scheduling() -> str:
    """This process's scheduling class (a real-time class is inherited from the real-time
    process that started it, then raised above its loop: `_above_the_loop`)."""
    try:
        policy = os.sched_getscheduler(0)
        prio = os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return "unknown"
    names = {getattr(os, n, None): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR")}
    name = names.get(policy, str(policy))
    return f"{name} priority {prio}" if prio else f"{name} (nice {os.getpriority(0, 0)})"


def serve(conn: Connection) -> None:
    spec: WorldSpec = conn.recv()
    try:
        world = World(spec)
        _above_the_loop()  # every thread the world started, and this one
    except Exception as exc:
        conn.send(WorldReply(0, error=f"{type(exc).__name__}: {exc}"))
        return
    try:
        conn.send(
            WorldReady(
                world.stimulator_path,
                world.encoder_path,
                os.getpid(),
                world.description(),
                world.encoder_paths,
                world.imu_paths,
            )
        )
        while True:
            if spec.parent_pid and os.getppid() != spec.parent_pid:
                return  # the parent died (we were re-parented)
            world.housekeeping()
            if not conn.poll(PARENT_CHECK_S):
                continue
            msg = conn.recv()  # EOFError: the parent is gone
            if msg is None:
                return
            value, error = None, None
            try:
                if msg.method not in COMMANDS:
                    raise ValueError(f"unknown mock-world command {msg.method!r}")
                value = getattr(world, msg.method)(*msg.args)
            except Exception as exc:
                error = f"{type(exc).__name__}: {exc}"
            if msg.reply:
                conn.send(WorldReply(msg.seq, value, error))
    except (EOFError, OSError):
        return
    finally:
        world.close()


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the application's to handle
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    # Many device threads share this interpreter: hand it over quickly, so an answer that is
    # due is not held back a 5 ms switch interval per thread in its way.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    conn = Connection(int(argv[0]))
    try:
        serve(conn)
    finally:
        with contextlib.suppress(OSError):
            conn.close()


if __name__ == "__main__":  # run as the module itself, so its messages pickle under its name
    from fesapp.session.world import process

    process.main()
