"""The in-process rig: a stimulator and an angle sensor behind the drivers' interfaces, real or
mock, opened and driven in this process (`LocalRig`, one implementation of `rigs.rig.Rig`).

The mock rig is the real drivers talking the real wire protocols to emulated devices: the
RehaStim2 emulator behind `mock-rehastim2://NAME` or the P24 emulator behind `mock-p24://NAME`
(pyserial; `device=` chooses, see `fesapp.session.rigs.devices`), the CiA 406 encoder emulator on a
python-can virtual bus, and a virtual arm that turns the delivered stimulation into muscle input
for a simulated patient (the same plant simulation as `fesapp simulate`) and the arm's angle into
encoder counts. With a simulated clock the whole world advances only when the control loop's
schedule does, so a session is deterministic and runs as fast as the computation allows. On the
real clock the same devices (`mock_devices`) run in a process of their own instead
(`fesapp.session.world.process`), reached over ptys.
"""

from __future__ import annotations

import contextlib
import gc
import threading
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from drivers.base import AngleSensor, Clock, ManualClock, MonotonicClock, Stimulator
from fesapp.control.patient import SimulatedPatient
from fesapp.session.rigs.mock_arm import MockArmSettings, _ArmPlant

if TYPE_CHECKING:
    from fesapp.session.faults import FaultPlan
    from fesapp.session.rigs.rig import OnRunning
    from fesapp.session.trial.loop import TrialResult
    from fesapp.session.trial.plan import TrialPlan


@dataclass
class LocalRig:
    """A rig whose devices (and, mock, the emulators and the arm) are in this process; its
    trials run on a thread of this process (`run_trial`)."""

    stimulator: Stimulator
    sensor: AngleSensor
    clock: Clock
    kind: str  # "mock" | "hardware"
    emulator: object | None = None  # RehaStim2Emulator or P24Emulator (mock)
    encoder_emulator: object | None = None  # EncoderEmulator (mock)
    arm: object | None = None  # VirtualArm (mock)
    patient: SimulatedPatient | None = None
    arm_plant: object | None = None  # the arm's plant adapter (fault injection: offset_rad)
    description: dict = field(default_factory=dict)
    _world_lock: threading.Lock = field(default_factory=threading.Lock)
    _world_thread: threading.Thread | None = None
    _world_stop: threading.Event = field(default_factory=threading.Event)
    device: str = "rehastim2"  # a key of fesapp.session.rigs.devices.DEVICES
    notice: str | None = None  # no real-time process here

    @property
    def simulated(self) -> bool:
        return isinstance(self.clock, ManualClock)

    def world_tick(self, now: float, *, move_arm: bool = True) -> None:
        """Simulated time reached `now`: the emulated devices (and the arm) advance one step.
        `move_arm=False` only delivers what the devices owe, the arm held where it is."""
        if self.kind != "mock":
            return
        with self._world_lock:
            self.emulator.poll(now)  # type: ignore[union-attr]
            if move_arm:
                self.arm.tick()  # type: ignore[union-attr]
            self.encoder_emulator.poll(now)  # type: ignore[union-attr]

    def imu_joints(self) -> list[tuple[str, Any]]:
        """(joint, ImuJointSensor) of every joint whose angle comes from two IMUs."""
        from drivers.xsens.angle_sensor import ImuJointSensor

        names = getattr(self.sensor, "joints", None) or ("joint",)
        parts = getattr(self.sensor, "sensors", None) or (self.sensor,)
        return [(j, s) for j, s in zip(names, parts, strict=True)
                if isinstance(s, ImuJointSensor)]  # fmt: skip

    def zero_rest_pose(self, duration_s: float, period_s: float) -> list[tuple[str, Any]]:
        """The rest-pose zeroing of every IMU joint over one window of `duration_s`, the arm
        held in the rest pose (mock: the world advances, the arm not moved); returns (joint,
        RestPose) per IMU joint. RestPoseError (drivers.xsens.angle_sensor) names a joint
        whose segments moved; a sensor fault is raised as it comes."""
        joints = self.imu_joints()
        if not joints:
            return []
        if self.kind == "mock":  # the patient brings the arm to the rest pose
            self.hold_rest()
        self._until_measuring(joints, period_s)
        for _, sensor in joints:
            sensor.check()  # what the devices sent before the window is read now
        start = self.clock.now()
        if self.simulated:
            for _ in range(max(1, round(duration_s / period_s))):
                now = self.clock.advance(period_s)  # type: ignore[attr-defined]
                self.world_tick(now, move_arm=False)
                self.stimulator.service(now)
                for _, sensor in joints:
                    sensor.check()  # read what came, as the trial loop does each period
        else:
            import time

            while self.clock.now() < start + duration_s:
                time.sleep(period_s)
                for _, sensor in joints:
                    sensor.check()
        end = self.clock.now()
        return [(j, sensor.zero_window(start, end)) for j, sensor in joints]

    def hold_rest(self) -> None:
        """The patient brings the arm to the rest pose and holds it there, relaxed (mock): the
        encoders read 0 and the segments are posed at rest. On the real clock the arm keeps
        ticking meanwhile: relaxed and not stimulated, it stays at rest."""
        with self._world_lock:
            if not self.simulated and self.patient is not None:
                self.patient.begin_rest(getattr(self.patient, "trial", 1))  # type: ignore[arg-type]
            self.encoder_emulator.set_angle(0.0)  # type: ignore[union-attr]

    def _until_measuring(self, joints: list[tuple[str, Any]], period_s: float) -> None:
        """Wait (simulated: advance, the arm held) until every IMU of `joints` sends, at most
        MEASURING_WAIT_S: a device that restarted is silent for its boot and its 500 ms wake-up
        window (vendor "WakeUp and State messages"). Its ImuStale then is expected: recorded
        by the sensor, not raised here."""
        import time

        from drivers.errors import ImuStale

        imus = {id(i): i for _, s in joints for i in (s.proximal, s.distal)}.values()
        for _ in range(round(MEASURING_WAIT_S / period_s)):
            for _, sensor in joints:
                with contextlib.suppress(ImuStale):
                    sensor.check()
            if not any(imu.is_stale() for imu in imus):
                return
            if not self.simulated:
                time.sleep(period_s)
                continue
            now = self.clock.advance(period_s)  # type: ignore[attr-defined]
            self.world_tick(now, move_arm=False)
            self.stimulator.service(now)

    def begin_movement(self, trial: int, rest: bool = False) -> None:
        """The patient starts a trial from rest (mock: the virtual patient's trial k)."""
        if self.patient is None:
            return
        with self._world_lock:
            if rest:
                self.patient.begin_rest(trial)
            else:
                self.patient.begin_trial(trial)
            self.arm_plant.offset_rad = 0.0  # type: ignore[union-attr]
            self.encoder_emulator.set_angle(0.0)  # type: ignore[union-attr]

    def start_world(self, period_s: float) -> None:
        """Real-time mock (or bench): a thread ticks the arm at the control period."""
        if self.arm is None or self.simulated or self._world_thread is not None:
            return

        def run() -> None:
            clock = self.clock
            nxt = clock.now()
            while not self._world_stop.is_set():
                nxt += period_s
                delay = nxt - clock.now()
                if delay > 0:
                    self._world_stop.wait(delay)
                with self._world_lock:
                    self.arm.tick()  # type: ignore[union-attr]

        self._world_thread = threading.Thread(target=run, name="mock-arm", daemon=True)
        self._world_thread.start()

    def run_trial(
        self, plan: TrialPlan, faults: FaultPlan | None, on_running: OnRunning
    ) -> TrialResult:
        """The trial on a thread of its own (see `trial.setup`); while it runs, `on_running`
        holds its loop, so `estop()` and `live()` reach it from any thread."""
        from fesapp.session.trial.setup import TrialSetUp, on_loop_thread

        if not self.simulated:
            gc.collect()  # now, while nothing runs: it can hold the interpreter for ~100 ms
        setup = TrialSetUp(self, plan, faults)
        on_running(setup.prepare())
        try:
            return on_loop_thread(not self.simulated, setup.run)
        finally:
            on_running(None)

    def device_identities(self) -> dict[str, Any]:
        from fesapp.session.rigs.devices import rig_identities

        return rig_identities(self)

    def recover_devices(self, channels: list[int], frequency_hz: float) -> None:
        from fesapp.session.recover import recover_devices

        recover_devices(self, channels, frequency_hz)

    def close_devices(self) -> list[Exception]:
        """Close the stimulator (stimulation stops) and the sensor, each whatever the other
        did; returns their errors, for `close` to raise the first after its own clean-up."""
        errors = []
        for closer in (self.stimulator.close, self.sensor.close):
            try:
                closer()
            except Exception as exc:  # keep closing the rest; report after
                errors.append(exc)
        return errors

    def close(self) -> None:
        """Leave the rig safe: stop stimulation, release the devices, stop the mock world."""
        errors = self.close_devices()
        self._world_stop.set()
        if self._world_thread is not None:
            self._world_thread.join(timeout=1.0)
        if self.kind == "mock":
            from fesapp.session.rigs.devices import device

            self.encoder_emulator.close()  # type: ignore[union-attr]
            if self.emulator is not None:  # None: the stimulator is emulated elsewhere
                device(self.device).remove_emulator(self.emulator.name)  # type: ignore[union-attr]
        elif self.encoder_emulator is not None:  # bench: a real stimulator, a virtual arm
            self.encoder_emulator.close()  # type: ignore[attr-defined]
        if errors:
            raise errors[0]


def open_mock_rig(
    patient: SimulatedPatient,
    *,
    realtime: bool = False,
    settings: MockArmSettings | None = None,
    name: str | None = None,
    clock: Clock | None = None,
    device: str = "rehastim2",
) -> LocalRig:
    """Emulated devices + real drivers + virtual arm, all in this process. Not yet connected
    (see `connect_rig`). Real-time mock sessions put the devices in a process of their own
    instead (`fesapp.session.world.process`)."""
    from drivers.can_encoder import CanEncoder
    from fesapp.session.rigs.devices import device as stimulator_device

    stim_device = stimulator_device(device)
    s = settings or MockArmSettings()
    clock = clock or (MonotonicClock() if realtime else ManualClock())
    parts = mock_devices(patient, s, clock, device, name)
    stimulator = stim_device.open(stim_device.mock_url(parts.name), clock)
    # Polled: the loop drains the bus each sample and ages the angle by the frame's receive
    # timestamp (no receive thread competing with the loop for the interpreter).
    sensor = CanEncoder(
        s.node_id, interface="virtual", channel=parts.channel, clock=clock, threaded=False
    )
    return LocalRig(
        stimulator,
        sensor,
        clock,
        "mock",
        parts.emulator,
        parts.encoder_emulator,
        parts.arm,
        patient,
        parts.plant,
        device=device,
        description={
            "kind": "mock",
            "device": device,
            "stimulator": stim_device.mock_url(parts.name),
            "can": f"virtual:{parts.channel}",
            "node_id": s.node_id,
            "recruitment": recruitment(s),
        },
    )


@dataclass
class MockDevices:
    """The emulated world of a mock rig: stimulator emulator, encoder emulator on a virtual
    CAN bus `channel`, and the virtual arm driven by the emulator's output (what the emulated
    device delivers)."""

    name: str
    emulator: Any
    channel: str
    encoder_emulator: Any
    arm: Any
    plant: _ArmPlant


def mock_devices(
    patient: SimulatedPatient,
    s: MockArmSettings,
    clock: Clock,
    device: str = "rehastim2",
    name: str | None = None,
    emulator: Any = None,
) -> MockDevices:
    """`emulator`: a stimulator emulator made by the caller (else one of `device`, registered
    under `name` for its mock URL)."""
    from drivers.mock.arm import RecruitmentCurve, VirtualArm
    from drivers.mock.encoder import EncoderEmulator, unique_channel
    from fesapp.session.rigs.devices import device as stimulator_device

    name = name or getattr(emulator, "name", None) or f"rig-{uuid.uuid4().hex[:10]}"
    if emulator is None:
        emulator = stimulator_device(device).create_emulator(name, clock)
    channel = unique_channel()
    encoder_emu = EncoderEmulator(
        channel, s.node_id, clock=clock, noise_counts=s.encoder_noise_counts
    )
    curve = RecruitmentCurve(s.threshold_nC, s.gain_per_nC, s.saturation_nC)
    chans = s.channels

    def stimulation():
        out = emulator.output()
        return {ch: out[ch] for ch in chans}

    plant = _ArmPlant(patient)
    arm = VirtualArm(
        plant,
        stimulation,
        [encoder_emu],
        channels=chans,
        curves=[curve] * len(chans),
        delay_ms=s.delay_ms,
        period_s=s.period_s,
    )
    return MockDevices(name, emulator, channel, encoder_emu, arm, plant)


def open_multi_mock_rig(
    arm: Any,
    joints: Sequence[str],
    settings: MockArmSettings | None = None,
    *,
    name: str | None = None,
    device: str = "rehastim2",
    realtime: bool = False,
    sensors: Sequence[str] | None = None,
) -> LocalRig:
    """A multi-joint mock rig, on the simulated clock or (`realtime`) the real one with the
    emulators' and the arm's threads in this process: one stimulator emulator with a channel per
    joint (`settings.channels`, joint j on the j-th: the channel the session chose for it,
    fesapp.session.joints.joint_channels; default joint j on channel j + 1), one CiA 406
    encoder emulator and real CanEncoder driver per joint (node ids 1..o, each on its own
    virtual bus), read as one `JointSensors`, and the virtual arm driving the coupled arm `arm`
    (fesapp.control.multijoint.arm.CoupledArm). The muscles' electromechanical delays are the
    arm's own, per channel (its phases' delays), so the virtual arm adds none.

    `sensors[j]` is joint j's sensor: "encoder" (the default) or "imu": two Xsens MTi
    emulators, one on each segment the joint links (drivers.mock.segments.JOINTS: the shoulder
    trunk -> upper arm, the elbow upper arm -> forearm, the wrist forearm -> hand; one per
    segment, shared by the joints that meet there), each behind `mock-xsens://NAME` and read by
    the real `XsensImu` driver, polled (`threaded=False`), as one `ImuJointSensor`. The coupled
    arm's angles set a `SegmentPose` every tick (whatever each joint's sensor: an encoder
    joint moves the segments too) and each emulator reports its segment's orientation, its
    sensor mounted at a fixed arbitrary rotation known to the joint model, with the
    emulator's default noise and heading drift. On the simulated clock the IMUs are switched on
    a second before the session (the clock starts at 1 s): booted, WakeUp unanswered, in
    Measurement State (vendor "WakeUp and State messages"), as a device that was on before the
    host opened it; on the real clock they power up with the rig (each emulator a thread) and
    the driver's open finds them booting or waking up."""
    s = settings or MockArmSettings(channels=tuple(range(1, len(joints) + 1)), delay_ms=0.0)
    if len(s.channels) != len(joints):
        raise ValueError(f"{len(s.channels)} channels for {len(joints)} joints: one per joint")
    kinds = tuple(sensors) if sensors else ("encoder",) * len(joints)
    if len(kinds) != len(joints) or any(k not in JOINT_SENSORS for k in kinds):
        raise ValueError(f"one sensor per joint, each one of {JOINT_SENSORS}; got {kinds}")
    clock = MonotonicClock() if realtime else ManualClock()
    name = name or f"rig-{uuid.uuid4().hex[:10]}"
    imus = _MockImus(name, [j for j, k in zip(joints, kinds, strict=True) if k == "imu"], clock)
    try:
        return _multi_rig(arm, joints, kinds, s, name, device, clock, imus)
    except BaseException:
        imus.close()  # no emulator left registered under the rig's name
        raise


def _multi_rig(
    arm: Any,
    joints: Sequence[str],
    kinds: tuple[str, ...],
    s: MockArmSettings,
    name: str,
    device: str,
    clock: Clock,
    imus: _MockImus,
) -> LocalRig:
    from drivers.can_encoder import CanEncoder
    from drivers.joints import JointSensors
    from fesapp.session.rigs.devices import device as stimulator_device
    from fesapp.session.rigs.joint_devices import joint_mock_devices

    stim_device = stimulator_device(device)
    parts = joint_mock_devices(
        arm, joints, s, clock, device, name=name, sensors=kinds, also_moves=imus.pose.target
    )
    buses = dict(zip(parts.encoder_joints, parts.buses, strict=True))
    nodes = dict(zip(parts.encoder_joints, parts.node_ids, strict=True))
    angle_sensors = [
        CanEncoder(nodes[j], interface="virtual", channel=buses[j], clock=clock, threaded=False)
        if k == "encoder"
        else imus.joint_sensor(j)
        for j, k in zip(joints, kinds, strict=True)
    ]
    described = joints_described(
        joints, s.channels, kinds, {j: f"virtual:{buses[j]}" for j in buses}, nodes,
        {seg: imus.url(seg) for seg in imus.segments},
    )  # fmt: skip
    return LocalRig(
        stim_device.open(stim_device.mock_url(name), clock),
        JointSensors(joints, angle_sensors),
        clock,
        "mock",
        parts.emulator,
        _Encoders(list(parts.encoders), imus),
        parts.arm,
        arm,
        parts.plant,
        device=device,
        description={
            "kind": "mock",
            "device": device,
            "stimulator": stim_device.mock_url(name),
            "joints": described,
            "recruitment": recruitment(s),
        },
    )


JOINT_SENSORS = ("encoder", "imu")
MEASURING_WAIT_S = 2.0  # before a rest-pose zeroing: the longest wait for every IMU to send
# Each emulated MTi sits on its segment at a fixed rotation (sensor in segment), arbitrary as
# a therapist's strapping is; the joint model knows it (the axis in the proximal sensor's
# frame), as the docs' "from the mounting when it is known".
IMU_MOUNTINGS = {
    "trunk": (0.2, -0.3, 1.1),
    "upper_arm": (0.3, 1.2, -0.2),
    "forearm": (-1.0, 0.2, 0.6),
    "hand": (0.5, -0.4, 0.9),
}  # rotation vectors [rad]
IMU_POWER_UP_S = 1.0  # the IMUs were switched on this long before the session
IMU_RECORD_LIMIT = 10_000  # frames each emulated MTi keeps in its record (a session is long)


def imu_mountings() -> dict[str, Any]:
    """Each segment's sensor mounting (IMU_MOUNTINGS) as a quaternion, sensor in segment."""
    from drivers.xsens import quaternion as qm

    return {seg: qm.from_rotation_vector(v) for seg, v in IMU_MOUNTINGS.items()}


def imu_joint_sensor(joint: str, drivers: dict[str, Any], mountings: dict[str, Any]) -> Any:
    """The `ImuJointSensor` of `joint` on the drivers of its two segments (`drivers`: segment
    -> XsensImu), the joint model from the rest pose and the proximal sensor's mounting (known,
    as a therapist's strapping is)."""
    from drivers.mock.segments import JOINTS, SegmentPose
    from drivers.xsens.angle_sensor import ImuJointSensor
    from drivers.xsens.joint_angle import JointAngle

    proximal, distal = JOINTS[joint]
    axis, rest = SegmentPose().joint_model(joint, mountings[proximal])
    return ImuJointSensor(drivers[proximal], drivers[distal], JointAngle(axis, rest),
                          name=joint)  # fmt: skip


def joints_described(
    joints: Sequence[str],
    channels: Sequence[int],
    kinds: Sequence[str],
    cans: dict[str, str],
    nodes: dict[str, int],
    imu_urls: dict[str, str],
) -> dict[str, dict[str, Any]]:
    """A multi-joint mock rig's `joints` description: each joint's channel and sensor, an
    encoder joint's bus (`cans[joint]`) and node id, an IMU joint's segments and their ports
    (`imu_urls`: segment -> port)."""
    from drivers.mock.segments import JOINTS

    out: dict[str, dict[str, Any]] = {}
    for j, ch, kind in zip(joints, channels, kinds, strict=True):
        if kind == "encoder":
            out[j] = {"channel": ch, "sensor": "encoder", "can": cans[j], "node_id": nodes[j]}
            continue
        proximal, distal = JOINTS[j]
        out[j] = {
            "channel": ch,
            "sensor": "imu",
            "segments": [proximal, distal],
            "imu": {seg: imu_urls[seg] for seg in (proximal, distal)},
            "rest_pose": "shoulder 10 deg flexion, 5 deg abduction; elbow 90 deg flexion; "
            "wrist 0 deg (drivers.mock.segments.REST_DEG)",
        }
    return out


class _MockImus:
    """The emulated MTi of a multi-joint mock rig: one per segment its IMU joints need, on the
    rig's clock (simulated, or real: each emulator a thread), each with its real driver
    (polled), and the pose that feeds them."""

    def __init__(self, rig_name: str, joints: Sequence[str], clock: Clock) -> None:
        from drivers.mock.segments import JOINTS, SEGMENTS, SegmentPose
        from drivers.mock.xsens import registry

        self.pose = SegmentPose()
        self.joints = list(joints)
        wanted = {seg for j in self.joints for seg in JOINTS[j]}
        self.segments = [seg for seg in SEGMENTS if seg in wanted]
        self.emulators: dict[str, Any] = {}
        self.drivers: dict[str, Any] = {}
        self._registry = registry
        if not self.segments:
            return
        from drivers.xsens.driver import XsensImu

        self.mountings = imu_mountings()
        for i, seg in enumerate(self.segments):
            self.emulators[seg] = registry.create(
                f"{rig_name}-{seg}",
                clock,
                orientation=self.pose.sensor(seg, self.mountings[seg]),
                seed=i + 1,
                device_id=0x037001A2 + i,
                record_limit=IMU_RECORD_LIMIT,
            )
            self.drivers[seg] = XsensImu(
                self.url(seg), name=f"imu {seg}", clock=clock, threaded=False
            )
        if isinstance(clock, ManualClock):
            for _ in range(round(IMU_POWER_UP_S / 0.01)):  # switched on before the session
                self.poll(clock.advance(0.01))

    def url(self, segment: str) -> str:
        return f"mock-xsens://{self.emulators[segment].name}"

    def joint_sensor(self, joint: str) -> Any:
        return imu_joint_sensor(joint, self.drivers, self.mountings)

    def poll(self, now: float) -> None:
        for emu in self.emulators.values():
            if not emu.realtime:  # on the real clock each emulator is its own thread
                emu.poll(now)

    def silence(self, seconds: float) -> None:
        for emu in self.emulators.values():
            emu.silence(seconds)

    def close(self) -> None:
        for emu in self.emulators.values():
            self._registry.remove(emu.name)


class _Encoders:
    """A multi-joint mock rig's encoder emulators (and its emulated IMUs, `imus`), addressed
    as the rig addresses its one encoder: polled each world tick, set to 0 (the rest pose) at
    a trial's start, silenced together by a `sensor-dropout`."""

    def __init__(self, encoders: Sequence[Any], imus: Any = None) -> None:
        """`imus`: a `_MockImus` or the mock world's `ImuPtys` (pose, silence, close)."""
        self.encoders = list(encoders)
        self.imus = imus

    def poll(self, now: float) -> None:
        for e in self.encoders:
            e.poll(now)
        if self.imus is not None and hasattr(self.imus, "poll"):
            self.imus.poll(now)

    def set_angle(self, rad: float) -> None:
        for e in self.encoders:
            e.set_angle(rad)
        if self.imus is not None:
            for joint in ("shoulder", "elbow", "wrist"):
                self.imus.pose.set_angle(joint, rad)

    def dropout(self, seconds: float) -> None:
        for e in self.encoders:
            e.dropout(seconds)
        if self.imus is not None:
            self.imus.silence(seconds)

    def close(self) -> None:
        for e in self.encoders:
            e.close()
        if self.imus is not None:
            self.imus.close()


def recruitment(s: MockArmSettings) -> dict[str, float]:
    return {
        "threshold_nC": s.threshold_nC,
        "gain_per_nC": s.gain_per_nC,
        "saturation_nC": s.saturation_nC,
        "muscle_delay_ms": s.delay_ms,
    }


def open_hardware_rig(
    serial_url: str,
    can_interface: str,
    can_channel: str,
    node_id: int = 1,
    device: str = "rehastim2",
) -> LocalRig:
    """The clinic's rig: a stimulator (RehaStim2 or P24) on a serial port and a CANopen
    encoder on a CAN bus. An emulator's URL (mock-..., any case) is refused: a session on the
    emulators is a mock session and must be recorded as one."""
    if serial_url.split("://", 1)[0].strip().lower().startswith("mock"):
        raise ValueError(f"{serial_url!r} is an emulated device, not a hardware port")
    from drivers.can_encoder import CanEncoder
    from fesapp.session.rigs.devices import device as stimulator_device

    clock = MonotonicClock()
    return LocalRig(
        stimulator_device(device).open(serial_url, clock),
        CanEncoder(
            node_id, interface=can_interface, channel=can_channel, clock=clock, threaded=False
        ),
        clock,
        "hardware",
        device=device,
        description={
            "kind": "hardware",
            "device": device,
            "stimulator": serial_url,
            "can": f"{can_interface}:{can_channel}",
            "node_id": node_id,
        },
    )


def open_bench_rig(
    serial_url: str,
    patient: SimulatedPatient,
    settings: MockArmSettings | None = None,
    device: str = "rehastim2",
) -> LocalRig:
    """A real stimulator (RehaStim2 or P24) at `serial_url` (a serial device or any pyserial
    URL, e.g. the pty of `fesapp mock-devices --pty`) with a virtual arm and an emulated encoder:
    the arm is driven by what the stimulator acknowledged (`delivered()`), on the real clock.
    The clinical engineer's bench test with the stimulator on a resistor load, before a patient
    is connected."""
    from drivers.can_encoder import CanEncoder
    from drivers.mock.arm import RecruitmentCurve, VirtualArm
    from drivers.mock.encoder import EncoderEmulator, unique_channel
    from fesapp.session.rigs.devices import device as stimulator_device

    s = settings or MockArmSettings()
    clock = MonotonicClock()
    channel = unique_channel()
    encoder_emu = EncoderEmulator(
        channel, s.node_id, clock=clock, noise_counts=s.encoder_noise_counts
    )
    sensor = CanEncoder(s.node_id, interface="virtual", channel=channel, clock=clock, threaded=True)
    plant = _ArmPlant(patient)
    rig = LocalRig(
        stimulator_device(device).open(serial_url, clock),
        sensor,
        clock,
        "bench",
        None,
        encoder_emu,
        None,
        patient,
        plant,
        {
            "kind": "bench",
            "device": device,
            "stimulator": serial_url,
            "can": f"virtual:{channel}",
            "muscle_delay_ms": s.delay_ms,
        },
        device=device,
    )

    def stimulation() -> dict:
        delivered = rig.stimulator.delivered() or []  # the driver in use (re-made on reconnect)
        by_ch = {d.channel: d for d in delivered}
        return {ch: _Acknowledged(by_ch.get(ch)) for ch in s.channels}

    curve = RecruitmentCurve(s.threshold_nC, s.gain_per_nC, s.saturation_nC)
    rig.arm = VirtualArm(
        plant,
        stimulation,
        [encoder_emu],
        channels=s.channels,
        curves=[curve] * len(s.channels),
        delay_ms=s.delay_ms,
        period_s=s.period_s,
    )
    return rig


class _Acknowledged:
    """A channel's acknowledged stimulation in the shape the virtual arm reads."""

    def __init__(self, stim: object | None) -> None:
        self.pulse_width_us = getattr(stim, "pulse_width_us", 0)
        self.current_mA = getattr(stim, "current_mA", 0)
        self.active = self.pulse_width_us > 0
