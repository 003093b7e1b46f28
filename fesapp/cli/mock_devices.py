"""`fesapp mock-devices`: run emulated devices that other programs can connect to."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from typing import Any

from fesapp.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "mock-devices",
        help="run emulated devices (a stimulator on a pseudo-terminal)",
        description=(
            "Run a stimulator emulator and expose it as a serial device: a RehaStim2 speaking "
            "ScienceMode2 (prints 'rehastim2: PATH'; open PATH at 460800 8E1) or, with "
            "--device p24, a RehaStim P24 speaking ScienceMode4 mid level (prints 'p24: PATH'; "
            "3000000 8N2); and a CiA 406 elbow encoder behind an emulated SLCAN USB-CAN adapter "
            "(prints 'encoder: PATH (slcan)'; python-can interface slcan, channel PATH, node 1, "
            "500 kbit/s), reporting a virtual arm moved by the emulated stimulator's output; "
            "with --imu, one emulated Xsens MTi per segment (prints 'imu SEGMENT: PATH'; "
            "115200 8N1, Xbus), its orientation that of the virtual arm's segment; "
            "with --joints, a multi-joint world instead: the stimulator with a channel per "
            "joint, a coupled virtual arm, and each joint's sensor ('encoder JOINT: PATH "
            "(slcan, node N)', or 'imu SEGMENT: PATH' for each segment an IMU joint needs). "
            "Runs until Ctrl-C."
        ),
    )
    parser.add_argument(
        "--device",
        choices=("rehastim2", "p24"),
        default="rehastim2",
        help="which stimulator to emulate (default rehastim2)",
    )
    parser.add_argument(
        "--pty", action="store_true", help="expose the emulated stimulator on a pseudo-terminal"
    )
    parser.add_argument(
        "--seconds", type=float, default=None, help="stop by itself after S seconds"
    )
    parser.add_argument(
        "--protocol-version",
        type=int,
        default=1,
        help="version the RehaStim2 emulator's Init carries",
    )
    parser.add_argument(
        "--muscle-delay-ms",
        type=float,
        default=30.0,
        metavar="D",
        help="the virtual arm's electromechanical delay: the muscle answers the delivered "
        "stimulation D ms later (0-200, default 30)",
    )
    parser.add_argument(
        "--record",
        metavar="PATH",
        default=None,
        help=(
            "at exit, write the emulated stimulator's record to PATH (JSON): every pulse it "
            "delivered and every frame it received, with times on CLOCK_MONOTONIC (the "
            "host's time.monotonic(), comparable across processes)"
        ),
    )
    parser.add_argument(
        "--imu",
        metavar="SEGMENTS",
        default=None,
        help=(
            "also serve one emulated Xsens MTi per segment, each on its own pty, e.g. "
            "upper_arm,forearm or upper_arm,forearm,hand (segments: "
            + ", ".join(IMU_SEGMENTS)
            + "); the elbow follows the virtual arm's angle, the shoulder and wrist stay at rest"
        ),
    )
    parser.add_argument(
        "--joints",
        metavar="J1[:SENSOR],J2[,J3]",
        default=None,
        help=(
            "serve a multi-joint world (issue 25), as `fesapp session --mock --joints` takes "
            "it: e.g. shoulder:imu,elbow,wrist:imu; channel j (or --channels) drives joint j "
            "of a coupled "
            "virtual arm (reach3's joints, relaxed: only the stimulation moves it, each muscle "
            "after its own delay); a joint's sensor after a colon: encoder (default: a CiA 406 "
            "encoder behind its own SLCAN pty, node j) or imu (one MTi per segment it links: "
            "shoulder trunk->upper_arm, elbow upper_arm->forearm, wrist forearm->hand; mounted "
            "as the segments; docs/imu.md). Not with --imu or --muscle-delay-ms"
        ),
    )
    parser.add_argument(
        "--channels",
        metavar="C1,C2[,C3]",
        default=None,
        help=(
            "with --joints: each joint's stimulator channel, in the order of --joints (the "
            "channels a session chose: the channel whose limits name the joint, else joint j "
            "on channel j); default 1,2[,3]"
        ),
    )
    parser.set_defaults(func=run)


IMU_SEGMENTS = ("upper_arm", "forearm", "hand")  # drivers.mock.segments.SEGMENTS
IMU_RECORD_LIMIT = 10_000  # frames each IMU emulator keeps in its record (it runs for hours)
# The segment arm's rest pose (drivers.mock.segments.reaching at rest): the elbow at 90 deg of
# flexion, the mock world's elbow angle taken as extension from there (the reaching movement of
# the IMU arm, and reach3's triceps -> elbow extension).
REST_SHOULDER_DEG, REST_ABDUCTION_DEG, REST_ELBOW_DEG, REST_WRIST_DEG = 10.0, 5.0, 90.0, 0.0


def parse_imu_segments(text: str) -> list[str]:
    """`--imu upper_arm,forearm[,hand]`: the segments, in the order given; else one clear
    line (UsageError)."""
    known = f"segments are {', '.join(IMU_SEGMENTS)}, comma-separated"
    if not text.strip():
        raise UsageError(f"--imu: no segment given; {known}")
    names = [n.strip() for n in text.split(",")]
    unknown = [n for n in names if n not in IMU_SEGMENTS]
    if unknown:
        shown = ", ".join(repr(n) for n in unknown)
        raise UsageError(f"--imu: unknown segment(s) {shown}; {known}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise UsageError(f"--imu: segment(s) given twice: {', '.join(repeated)}")
    return names


def run(args: argparse.Namespace) -> int:
    if not args.pty:
        raise UsageError("nothing to expose: pass --pty to put the emulated stimulator on a pty")
    if args.seconds is not None and not args.seconds > 0:
        raise UsageError(f"--seconds must be positive, got {args.seconds}")
    if not 0 <= args.protocol_version <= 255:
        raise UsageError(f"--protocol-version must be 0-255, got {args.protocol_version}")
    check_muscle_delay(args.muscle_delay_ms)
    segments = parse_imu_segments(args.imu) if args.imu is not None else []
    joints = _parse_joints(args)
    if joints is None and getattr(args, "channels", None) is not None:
        raise UsageError("--channels gives the joints of --joints their channels: add --joints")
    if joints is not None:
        args.channels = _parse_channels(args, joints[0])  # refused before anything starts
    if sys.platform == "win32":
        raise UsageError("--pty needs a POSIX system (pseudo-terminals)")
    if args.device == "p24":
        from drivers.mock.p24 import P24Emulator

        emulator: Any = P24Emulator("pty")
        line = "serial 3000000 8N2 RTS/CTS"
    else:
        from drivers.mock.rehastim2 import RehaStim2Emulator

        emulator = RehaStim2Emulator("pty", protocol_version=args.protocol_version)
        line = "serial 460800 8E1"
    # Like hardware, the devices' timing must not follow the machine's load: the same
    # scheduling the real-time process asks for, where permitted (never a failure).
    from fesapp.session.realtime.priority import grant_priority, notice

    granted = notice(grant_priority()).replace("real-time process", "mock devices")
    # Ctrl-C stops it, as the listing says, also when it was started by a process that ignores
    # SIGINT (a script's background job; the real-time process and the mock world ignore it,
    # and their children inherit that): Python keeps an inherited SIG_IGN otherwise.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if joints is not None:
        return _run_joints(args, emulator, line, granted, *joints)
    world = _world(emulator, args.device, args.muscle_delay_ms)
    imus: dict[str, Any] = {}
    try:
        imus = _imus(world, segments)
        print(f"{args.device}: {world.stimulator_path}", flush=True)
        print(f"encoder: {world.encoder_path} (slcan)", flush=True)
        for segment, pty in imus.items():
            print(f"imu {segment}: {pty.path}", flush=True)
        if imus:
            line += "; imu 115200 8N1"
        print(f"{line}; {granted}; Ctrl-C to stop", file=sys.stderr, flush=True)
        deadline = None if args.seconds is None else time.monotonic() + args.seconds
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.05 if deadline is None else min(0.05, deadline - time.monotonic()))
                world.housekeeping()
        except KeyboardInterrupt:
            pass
    finally:
        for pty in imus.values():
            pty.stop()
        world.close()
        if args.record:
            write_record(args.record, emulator, args.device)
    extra = f", pulses delivered {len(emulator.pulses)}" if args.device == "p24" else ""
    print(
        f"{args.device}: received {len(emulator.received())} frames, sent "
        f"{len(emulator.sent())}, watchdog expiries {emulator.watchdog_expiries}{extra}",
        file=sys.stderr,
    )
    for segment, pty in imus.items():
        emu = pty.emulator
        print(f"imu {segment}: sent {emu.samples_sent} samples, resets {emu.resets}",
              file=sys.stderr)  # fmt: skip
    return 0


def _parse_joints(args: argparse.Namespace) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """`--joints`: the joints and their sensors (the session's syntax), or None without it."""
    if getattr(args, "joints", None) is None:
        return None
    if args.imu is not None:
        raise UsageError("--joints gives each IMU joint its segments' MTi: leave out --imu")
    if args.muscle_delay_ms != 30.0:
        raise UsageError("--joints: each muscle has its own delay (reach3's); leave out "
                         "--muscle-delay-ms")  # fmt: skip
    from fesapp.session.joints import parse_joint_sensors

    try:
        return parse_joint_sensors(args.joints)
    except ValueError as exc:
        raise UsageError(f"--joints: {exc}") from None


def _parse_channels(args: argparse.Namespace, joints: tuple[str, ...]) -> tuple[int, ...]:
    """`--channels`: one distinct stimulator channel 1-8 per joint (default: joint j on j)."""
    if getattr(args, "channels", None) is None:
        return tuple(range(1, len(joints) + 1))
    if isinstance(args.channels, tuple):
        return args.channels
    try:
        channels = tuple(int(c) for c in args.channels.split(","))
    except ValueError:
        raise UsageError(f"--channels: channel numbers 1-8, comma-separated, got "
                         f"{args.channels!r}") from None  # fmt: skip
    if len(channels) != len(joints) or len(set(channels)) != len(channels):
        raise UsageError(f"--channels: one distinct channel per joint ({','.join(joints)}), "
                         f"got {args.channels}")  # fmt: skip
    if not all(1 <= c <= 8 for c in channels):
        raise UsageError(f"--channels: the stimulator has channels 1-8, got {args.channels}")
    return channels


def _run_joints(args: argparse.Namespace, emulator: Any, line: str, granted: str,
                joints: tuple[str, ...], sensors: tuple[str, ...]) -> int:  # fmt: skip
    """The multi-joint world (fesapp.session.world.joints) until Ctrl-C or --seconds."""
    from fesapp.session.world.joints import JointsWorld
    from fesapp.session.world.process import SWITCH_INTERVAL_S

    sys.setswitchinterval(SWITCH_INTERVAL_S)
    channels = args.channels
    world = JointsWorld(emulator, joints, sensors, channels=channels)
    try:
        world.start()
        print(f"{args.device}: {world.stimulator_path}", flush=True)
        for j, kind in zip(joints, sensors, strict=True):
            if kind == "encoder":
                print(f"encoder {j}: {world.encoder_path(j)} (slcan, node {world.nodes[j]})",
                      flush=True)  # fmt: skip
        for segment, pty in world.imus.items():
            print(f"imu {segment}: {pty.path}", flush=True)
        channels_text = ", ".join(f"{ch} {j}" for ch, j in zip(channels, joints, strict=True))
        if world.imus:
            line += "; imu 115200 8N1"
        print(f"{line}; channels {channels_text}; {granted}; Ctrl-C to stop", file=sys.stderr,
              flush=True)  # fmt: skip
        deadline = None if args.seconds is None else time.monotonic() + args.seconds
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.05 if deadline is None else min(0.05, deadline - time.monotonic()))
        except KeyboardInterrupt:
            pass
    finally:
        world.close()
        if args.record:
            write_record(args.record, emulator, args.device)
    print(f"{args.device}: received {len(emulator.received())} frames, sent "
          f"{len(emulator.sent())}, watchdog expiries {emulator.watchdog_expiries}",
          file=sys.stderr)  # fmt: skip
    for segment, pty in world.imus.items():
        emu = pty.emulator
        print(f"imu {segment}: sent {emu.samples_sent} samples, resets {emu.resets}",
              file=sys.stderr)  # fmt: skip
    return 0


def _imus(world: Any, segments: list[str]) -> dict[str, Any]:
    """One MTi emulator per segment on its own pty (started), fed by a segment arm whose elbow
    follows the mock world's elbow angle (its newest tick: extension from 90 deg of flexion);
    the shoulder and the wrist stay in the rest pose. Sensors mounted as their segments
    (identity mounting): the elbow axis in the upper-arm sensor frame is
    `VirtualArm.elbow_axis`."""
    if not segments:
        return {}
    from drivers.mock.segments import VirtualArm
    from drivers.mock.xsens import XsensEmulator, XsensPty

    def still(deg: float):
        rad = math.radians(deg)
        return lambda t: rad

    def elbow(t: float) -> float:
        last = world.parts.arm.last  # one attribute read: the arm's newest tick
        angle = float(last.angles_rad[0]) if last is not None else 0.0
        return math.radians(REST_ELBOW_DEG) - angle

    arm = VirtualArm(shoulder_flexion=still(REST_SHOULDER_DEG), elbow=elbow,
                     wrist=still(REST_WRIST_DEG), abduction=still(REST_ABDUCTION_DEG))  # fmt: skip
    ptys: dict[str, Any] = {}
    try:
        for i, segment in enumerate(segments):
            emu = XsensEmulator(
                f"imu-{segment}",
                orientation=arm.sensor(segment),
                seed=i,
                device_id=0x037001A2 + i,
                record_limit=IMU_RECORD_LIMIT,
            )
            ptys[segment] = XsensPty(emu)
            ptys[segment].start()
    except BaseException:
        for pty in ptys.values():
            pty.stop()
        raise
    return ptys


def write_record(path: str, emulator: Any, device: str) -> None:
    """The emulator's own record: what the device delivered and received, when."""
    import json

    pulses = emulator.pulses if device == "p24" else emulator.delivered_pulses
    record = {
        "device": device,
        "clock": "CLOCK_MONOTONIC",
        "pulses": [[p.time, p.channel, p.pulse_width_us, p.current_mA] for p in pulses],
        "received": [
            [e.time, e.command, type(e.message).__name__, e.packet_number]
            for e in emulator.received()
        ],
        "watchdog_expiries": emulator.watchdog_expiries,
    }
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(record, f)
    os.replace(tmp, path)  # a reader never sees half a record


def check_muscle_delay(delay_ms: float) -> None:
    """`--muscle-delay-ms`: a delay the virtual arm can have (0-200 ms), else one clear line."""
    from drivers.mock.arm import MAX_DELAY_MS

    if not (math.isfinite(delay_ms) and 0.0 <= delay_ms <= MAX_DELAY_MS):
        raise UsageError(
            f"--muscle-delay-ms must be between 0 and {MAX_DELAY_MS:g} ms, got {delay_ms:g}"
        )


def _world(emulator: Any, device: str, delay_ms: float = 30.0) -> Any:
    """The emulated devices with the virtual arm: a patient at rest (no voluntary effort of
    its own), moved only by what the emulated stimulator delivers after the muscle's
    `delay_ms`, ticked every 10 ms."""
    from fesapp.control.patient import SimulatedPatient
    from fesapp.scenarios import builtin
    from fesapp.session.rigs.local import MockArmSettings
    from fesapp.session.world.process import SWITCH_INTERVAL_S, World, WorldSpec

    sc = builtin("paper")
    patient = SimulatedPatient(sc.patient, sc.config.N, sc.config.Ts, sc.config.kernel)
    patient.begin_rest(0)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    settings = MockArmSettings(delay_ms=delay_ms, period_s=sc.config.Ts)
    world = World(WorldSpec(patient, settings, device), emulator)
    world.start_world(sc.config.Ts)
    return world
