"""Assembling a session: configuration -> bank, engine, rig, stimulation map, runner.

The same call serves the headless command, the TUI and the tests, so what a therapist starts
from the screen is exactly what the tests run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from fesapp.control.bank import CandidateBank
from fesapp.control.clinical.config import clinical_options
from fesapp.control.config import CLINICAL_MODE, PAPER_MODE, EngineConfig, record
from fesapp.control.config import engine_config as build_engine_config
from fesapp.control.engine import EmmilcEngine
from fesapp.control.patient import SimulatedPatient
from fesapp.scenarios import builtin
from fesapp.session.realtime.client import RemoteRig
from fesapp.session.realtime.protocol import RigSpec
from fesapp.session.rigs.devices import device
from fesapp.session.rigs.local import (
    MockArmSettings,
    open_bench_rig,
    open_hardware_rig,
    open_mock_rig,
)
from fesapp.session.rigs.rig import Rig
from fesapp.session.runner import SessionRunner
from fesapp.session.safety.stimmap import ChannelCalibration, StimulationMap
from fesapp.session.settings import SENSOR_STALE_DEFAULT_S, SessionSettings
from fesapp.session.trial.recording import StoreRecorder
from fesapp.store import Actor, SafetyLimits, Store

MODES = {"paper": PAPER_MODE, "clinical": CLINICAL_MODE}
MIN_TARGET_RAD = math.radians(5.0)  # a smaller movement is not a therapy task (nor measurable)


class SessionConfigError(ValueError):
    """A session configuration the patient's limits or the device do not allow; `errors` lists
    every problem at once."""

    def __init__(self, errors: list[str]) -> None:
        self.errors = list(errors)
        super().__init__("; ".join(self.errors))


@dataclass(frozen=True)
class SessionConfig:
    """Everything a therapist chooses for a session (stored with it, in full)."""

    target_rad: float = 2.0  # the task: the motion kernel r~ (elbow extension)
    grid: dict[str, list[float]] = field(default_factory=lambda: dict(builtin("paper").grid))
    Q: float = 10.0
    mode: str = "clinical"
    dwell: int | str | None = None  # None: the mode's; "auto": from the bank's convergence
    N: int = 400
    Ts: float = 0.01
    frequency_hz: float = 25.0
    current_mA: int = 30
    channel: int = 1
    hardware: str = "mock"  # "mock" | "serial" | "bench" (real stimulator, virtual arm)
    device: str = "rehastim2"  # the stimulator: a key of fesapp.session.rigs.devices.DEVICES
    serial_url: str | None = None
    can_interface: str = "socketcan"
    can_channel: str = "can0"
    node_id: int = 1  # the encoder's CANopen node (hardware)
    # a saved rig (fesapp.session.rigs.saved): its name, file and settings, for the record
    saved_rig: dict[str, Any] | None = None
    realtime: bool = False  # mock only: real clock instead of simulated time
    # The output error [rad] the clinical estimator treats as noise on a rig (EngineConfig.
    # noise_floor): stimulation arrives as pulses at frequency_hz, not as the model's 100 Hz
    # input, and a real arm is not exactly second order; below about 1 degree of RMS mismatch
    # no change of the patient is declared and no k is reported as more precise than that.
    model_floor_rad: float = 0.02
    # The muscle's electromechanical delay [s] as the calibration ramp measured it (the time
    # from the first pulse-width step that moves the joint to the joint's answer): the delay
    # the clinical fit starts from. None: not measured (the fit scans from 0).
    input_delay_s: float | None = None
    # mock rigs: the virtual muscle's electromechanical delay [ms] (MockArmSettings.delay_ms)
    muscle_delay_ms: float = 30.0
    sensor_stale_s: float = SENSOR_STALE_DEFAULT_S  # the rig's sensor-staleness limit
    # The trial loop and the devices in their own process (realtime.worker): None = on the real
    # clock (real-time mock, hardware); simulated sessions stay in one process.
    rt_process: bool | None = None
    rt_priority: bool = True  # ask the OS for real-time priority and locked memory there
    # real-time mock: the emulated devices and the arm in a process of their own (the mock
    # world, reached over ptys by the real drivers); False: threads of the real-time process
    mock_world: bool = True
    # A multi-joint session (issue 25): the joints, e.g. ("shoulder", "elbow", "wrist"), each
    # on the channel whose limits name it, else joint j on channel j + 1
    # (fesapp.session.joints.joint_channels); empty: the single-joint elbow session, on
    # `channel`.
    joints: tuple[str, ...] = ()
    # Each joint's angle sensor, in the order of `joints`: "encoder" or "imu" (two Xsens MTi
    # on the joint's segments, docs/imu.md); empty: every joint on an encoder.
    joint_sensors: tuple[str, ...] = ()

    @property
    def uses_rt_process(self) -> bool:
        if self.rt_process is not None:
            return self.rt_process and (self.realtime or self.hardware != "mock")
        return self.realtime or self.hardware != "mock"

    # Stimulation map; a calibration ramp may replace threshold and gain.
    threshold_us: float = 60.0
    gain_us: float = 80.0

    def problems(self, limits: SafetyLimits) -> list[str]:
        """Everything about this configuration that the patient's limits forbid (empty: ok)."""
        errors = []
        t = self.target_rad
        if not (isinstance(t, int | float) and math.isfinite(t)):
            errors.append(f"the target angle must be a finite number, got {t!r}")
        else:
            if t < MIN_TARGET_RAD:
                errors.append(
                    f"the target angle {math.degrees(t):.1f} deg is below "
                    f"{math.degrees(MIN_TARGET_RAD):.0f} deg: no movement to learn"
                )
            lo, hi = limits.angle_window(self.channel)  # the channel's own, else the limits'
            if not lo < t < hi:
                errors.append(
                    f"the target angle {math.degrees(t):.1f} deg is outside the patient's "
                    f"joint-angle window {math.degrees(lo):.1f} to {math.degrees(hi):.1f} deg"
                    + (f" (channel {self.channel})" if (lo, hi) != limits.angle_window() else "")
                )
        if not self.joints:
            errors += single_joint_problems(self.channel, limits)
        if self.N * self.Ts > limits.max_trial_s:
            errors.append(
                f"a trial of {self.N * self.Ts:g} s is longer than the patient's max trial "
                f"length {limits.max_trial_s:g} s"
            )
        if self.frequency_hz > limits.max_frequency_hz:
            errors.append(
                f"stimulation frequency {self.frequency_hz:g} Hz exceeds the patient's limit "
                f"{limits.max_frequency_hz:g} Hz"
            )
        return errors

    def engine_config(self) -> EngineConfig:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {sorted(MODES)}, got {self.mode!r}")
        options: dict[str, Any] = dict(MODES[self.mode])
        if self.dwell == "auto":
            from fesapp.control.dwell import auto_dwell

            bank = CandidateBank.from_grid(self.grid)
            options["dwell"] = auto_dwell(bank, self.N, self.Ts, self.Q, (self.target_rad,))
        elif self.dwell is not None:
            options["dwell"] = int(self.dwell)
        if options["mode"] == "clinical":
            # One clinical mode: the settings the suite validates, from what is known of this
            # rig (docs/control.md, "On a rig"): pulses at frequency_hz, the model's mismatch
            # as noise, the measured muscle delay as the fit's starting point.
            options |= clinical_options(
                self.Ts,
                pulse_hz=self.frequency_hz,
                noise_rad=self.model_floor_rad,
                delay_s=self.input_delay_s,
            )
        return build_engine_config(
            N=self.N, Ts=self.Ts, kernel=(self.target_rad,), Q=self.Q, **options
        )

    def as_dict(self) -> dict[str, Any]:
        engine = record(self.engine_config())  # the flat record every stored session has
        return {
            "task": {
                "target_rad": self.target_rad,
                "N": self.N,
                "Ts": self.Ts,
                "durations_samples": list(self.grid["T"]),
            },
            "grid": {k: list(v) for k, v in self.grid.items()},
            "Q": self.Q,
            "dwell": engine["dwell"],
            "modes": {
                "mode": self.mode,
                "forgetting": engine["forgetting"],
                "on_switch": engine["on_switch"],
                "observer_gain": engine["observer_gain"],
                "hysteresis": engine["hysteresis"],
                "window": engine["window"],
                "change_ratio": engine["change_ratio"],
                "refine": engine["refine"],
                "fit_gain": engine["fit_gain"],
                "noise_floor_rad": engine["noise_floor"],
                "q_filter_hz": engine["q_filter_hz"],
                "drift_guard": engine["drift_guard"],
                "input_delay_s": self.input_delay_s,
            },
            "stimulation": {
                "channel": self.channel,
                "current_mA": self.current_mA,
                "frequency_hz": self.frequency_hz,
                "threshold_us": self.threshold_us,
                "gain_us": self.gain_us,
            },
            "stimulator": self.device,
            "safety": {"sensor_stale_s": self.sensor_stale_s},
            **self._joints_record(),
            "hardware": (
                {
                    "kind": "mock",
                    "realtime": self.realtime,
                    "rt_process": self.uses_rt_process,
                    "mock_world": self.uses_rt_process and self.mock_world,
                    "muscle_delay_ms": self.muscle_delay_ms,
                }
                if self.hardware == "mock"
                else {"kind": "bench", "serial_url": self.serial_url, "realtime": True}
                if self.hardware == "bench"
                else {
                    "kind": "serial",
                    "serial_url": self.serial_url,
                    "can_interface": self.can_interface,
                    "can_channel": self.can_channel,
                    "node_id": self.node_id,
                }
            ),
        }

    def _joints_record(self) -> dict[str, Any]:
        """The joints by their place in the order given (the session's build records the
        channels the patient's limits chose instead)."""
        if not self.joints:
            return {}
        from fesapp.session.joints import joint_specs

        return {
            "joints": [j.as_dict() for j in joint_specs(self.joints, sensors=self.joint_sensors)]
        }


SINGLE_JOINT = "elbow"  # the single-joint session's joint (the paper's elbow extension)


def single_joint_problems(channel: int, limits: SafetyLimits) -> list[str]:
    """The single-joint session stimulates the elbow's triceps on `channel`: refused when the
    patient's limits name another joint for that channel (its window is that joint's). An
    unnamed channel's window stays the elbow's, as before channels named joints; but where
    another channel names the elbow, that one is the elbow's (its electrodes are on the
    triceps), and stimulating an unnamed one instead is refused too."""
    try:
        joint = limits.channel(channel).joint
    except KeyError:
        return []  # a channel without limits: the stimulator's check refuses it
    elbow = limits.channel_of(SINGLE_JOINT)
    if joint is None and elbow is not None and elbow != channel:
        return [
            f"the patient's limits name channel {elbow} for the {SINGLE_JOINT}; the "
            f"single-joint session stimulates channel {channel}: the session uses channel "
            f"{elbow}, or an admin names the {SINGLE_JOINT}'s channel in the patient's limits"
        ]
    if joint is None or joint == SINGLE_JOINT:
        return []
    return [
        f"channel {channel}'s limits are set for the {joint}; the single-joint session puts "
        f"the {SINGLE_JOINT} on it: an admin names the {SINGLE_JOINT}'s channel in the "
        f"patient's limits, or the session uses the {SINGLE_JOINT}'s channel"
    ]


def build_session(
    store: Store,
    actor: Actor,
    patient_id: int,
    config: SessionConfig,
    patient: SimulatedPatient | None = None,
) -> SessionRunner:
    """A connected runner for `patient_id` (limits from the store), session recorded."""
    stimulator = device(config.device)  # an unknown device is refused before anything opens
    session_settings = SessionSettings(  # validated before any device is opened
        period_s=config.Ts, frequency_hz=config.frequency_hz, sensor_stale_s=config.sensor_stale_s
    )
    recorder = StoreRecorder(store, actor, patient_id)
    limits = recorder.limits()
    if config.joint_sensors and not config.joints:
        raise SessionConfigError(["joint sensors are given, but no joints: a single-joint "
                                  "session has its encoder"])  # fmt: skip
    if config.joints:
        return _build_joints_session(config, stimulator, session_settings, recorder, limits)
    stimulator.check(
        limits, channel=config.channel, current_mA=config.current_mA,
        frequency_hz=config.frequency_hz,
    )  # fmt: skip
    problems = config.problems(limits)
    if problems:
        raise SessionConfigError(problems)
    engine_config = config.engine_config()
    bank = CandidateBank.from_grid(config.grid)
    engine = EmmilcEngine(bank, engine_config)
    intention = None
    if config.hardware in ("mock", "bench"):
        if patient is None:
            sc = builtin("paper")
            patient = SimulatedPatient(sc.patient, config.N, config.Ts, (config.target_rad,))
        settings = MockArmSettings(
            channels=(config.channel,), delay_ms=config.muscle_delay_ms, period_s=config.Ts
        )
        if config.hardware == "bench":
            if not config.serial_url:
                raise ValueError("a bench rig needs the stimulator's serial port")
            if config.uses_rt_process:  # the real stimulator's port belongs to that process
                rig: Rig = RemoteRig(
                    RigSpec(
                        "bench",
                        patient=patient,
                        arm_settings=settings,
                        serial_url=config.serial_url,
                        priority=config.rt_priority,
                        device=config.device,
                    )
                )
            else:
                rig = open_bench_rig(config.serial_url, patient, settings, config.device)
        elif config.uses_rt_process:
            rig = RemoteRig(
                RigSpec(
                    "mock",
                    patient=patient,
                    arm_settings=settings,
                    priority=config.rt_priority,
                    mock_world=config.mock_world,
                    device=config.device,
                )
            )
        else:
            rig = open_mock_rig(
                patient, realtime=config.realtime, settings=settings, device=config.device
            )
        intention = patient.intention
    elif config.hardware == "serial":
        if not config.serial_url:
            raise ValueError("a serial rig needs the stimulator's serial port")
        if config.uses_rt_process:
            rig = RemoteRig(
                RigSpec(
                    "hardware",
                    serial_url=config.serial_url,
                    can_interface=config.can_interface,
                    can_channel=config.can_channel,
                    node_id=config.node_id,
                    priority=config.rt_priority,
                    device=config.device,
                )
            )
        else:
            rig = open_hardware_rig(
                config.serial_url,
                config.can_interface,
                config.can_channel,
                config.node_id,
                device=config.device,
            )
    else:
        raise ValueError(f"hardware must be 'mock', 'serial' or 'bench', got {config.hardware!r}")
    stim_map = StimulationMap(
        (
            ChannelCalibration(
                config.channel, config.threshold_us, config.gain_us, config.current_mA
            ),
        )
    )
    runner = SessionRunner(
        rig,
        engine,
        stim_map,
        limits,
        recorder,
        session_settings,
        intention=intention,
    )
    try:
        runner.connect()
        # what answered, as the drivers read it at connect, and the saved rig it came from
        rig.description["devices"] = rig.device_identities()
        if config.saved_rig is not None:
            rig.description["saved_rig"] = dict(config.saved_rig)
        runner.start(config.as_dict() | {"rig": rig.description})
    except BaseException:
        rig.close()
        raise
    return runner


def _build_joints_session(
    config: SessionConfig,
    stimulator: Any,
    session_settings: SessionSettings,
    recorder: StoreRecorder,
    limits: SafetyLimits,
) -> SessionRunner:
    """A multi-joint session (fesapp.session.joints), on the mock rig: on the simulated clock
    in this process; on the real clock (as single-joint sessions) the loop and the drivers in
    the real-time process and the emulated devices and the coupled arm in the mock world
    (`rt_process=False`: all on threads of this process; `mock_world=False`: the devices as
    threads of the real-time process)."""
    from fesapp.session.joints import (
        JointChannelError,
        joint_specs,
        joints_engine,
        joints_scenario,
        window_problems,
    )
    from fesapp.session.rigs.local import open_multi_mock_rig

    if config.hardware != "mock":
        raise SessionConfigError(["a multi-joint session runs on the mock rig only (for now)"])
    try:  # each joint on the channel its limits name, else joint j on channel j + 1
        specs = joint_specs(config.joints, sensors=config.joint_sensors, limits=limits)
    except JointChannelError as exc:
        raise SessionConfigError(exc.errors) from None
    allowed = {c.channel for c in limits.channels}
    missing = [s for s in specs if s.channel not in allowed]
    if missing:
        raise SessionConfigError(
            [
                f"the patient's limits do not allow channel {s.channel} (the {s.joint}'s "
                f"{s.muscle}): an admin sets its limits first"
                for s in missing
            ]
        )
    for spec in specs:
        stimulator.check(
            limits, channel=spec.channel, current_mA=config.current_mA,
            frequency_hz=config.frequency_hz,
        )  # fmt: skip
    problems = [
        p for p in config.problems(limits) if not p.startswith("the target angle")
    ] + window_problems(specs, limits)
    if problems:
        raise SessionConfigError(problems)
    if config.mode not in MODES:
        raise ValueError(f"mode must be one of {sorted(MODES)}, got {config.mode!r}")
    options: dict[str, Any] = dict(MODES[config.mode])
    if config.dwell not in (None, "auto"):
        options["dwell"] = int(config.dwell)
    if options["mode"] == "clinical":  # the single-joint session's clinical mode, per joint
        options |= clinical_options(
            config.Ts, pulse_hz=config.frequency_hz, noise_rad=config.model_floor_rad
        )
    ms = joints_scenario(config.joints)
    if ms.N != config.N or ms.Ts != config.Ts:
        raise SessionConfigError([f"the joints' reach is {ms.N} samples of {ms.Ts:g} s"])
    engine = joints_engine(ms, options)
    arm = ms.arm()
    names = tuple(s.joint for s in specs)
    # the muscles' delays are the coupled arm's own (per channel): the virtual arm adds none
    settings = MockArmSettings(
        channels=tuple(s.channel for s in specs), delay_ms=0.0, period_s=config.Ts
    )
    remote = config.realtime and config.uses_rt_process
    rig: Rig
    if remote:
        rig = RemoteRig(
            RigSpec(
                "mock",
                patient=arm,
                arm_settings=settings,
                priority=config.rt_priority,
                mock_world=config.mock_world,
                device=config.device,
                joints=names,
                sensors=tuple(s.sensor for s in specs),
            )
        )
    else:
        rig = open_multi_mock_rig(
            arm,
            names,
            settings,
            device=config.device,
            realtime=config.realtime,
            sensors=[s.sensor for s in specs],
        )
    stim_map = StimulationMap(
        tuple(
            ChannelCalibration(s.channel, config.threshold_us, config.gain_us, config.current_mA)
            for s in specs
        )
    )
    runner = SessionRunner(
        rig,
        engine,  # type: ignore[arg-type]
        stim_map,
        limits,
        recorder,
        session_settings,
        intention=arm.intention,
        joints=specs,
    )
    try:
        runner.connect()
        # the IMU joints' rest pose, the arm at rest before the voluntary trial (RestPoseError:
        # no session is recorded; the therapist zeroes again with the arm still)
        runner.zero_rest_pose()
        rig.description["devices"] = rig.device_identities()
        record_config = config.as_dict()
        # the task is per joint (config["joints"]): no single target or duration grid
        record_config["task"] |= {"target_rad": None, "durations_samples": None}
        record_config["stimulation"]["channel"] = None
        record_config["stimulation"]["channels"] = [s.channel for s in specs]
        record_config["joints"] = [s.as_dict() for s in specs]  # on the channels chosen
        # what ran: the real-time process (and in it the mock world), or this process alone
        record_config["hardware"] |= {
            "rt_process": remote,
            "mock_world": remote and config.mock_world,
        }
        runner.start(record_config | {"rig": rig.description})
    except BaseException:
        rig.close()
        raise
    return runner
