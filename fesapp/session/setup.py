"""Assembling a session: configuration -> bank, engine, rig, stimulation map, runner.

The same call serves the headless command, the TUI and the tests, so what a therapist starts
from the screen is exactly what the tests run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fesapp.control.bank import CandidateBank
from fesapp.control.engine import CLINICAL_MODE, PAPER_MODE, EmmilcEngine, EngineConfig
from fesapp.control.patient import SimulatedPatient
from fesapp.scenarios import builtin
from fesapp.session.recording import StoreRecorder
from fesapp.session.rig import (
    MockArmSettings,
    Rig,
    open_bench_rig,
    open_hardware_rig,
    open_mock_rig,
)
from fesapp.session.runner import SessionRunner, SessionSettings
from fesapp.session.stimmap import ChannelCalibration, StimulationMap
from fesapp.store import Actor, Store

MODES = {"paper": PAPER_MODE, "clinical": CLINICAL_MODE}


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
    serial_url: str | None = None
    can_interface: str = "socketcan"
    can_channel: str = "can0"
    realtime: bool = False  # mock only: real clock instead of simulated time
    # Stimulation map; a calibration ramp may replace threshold and gain.
    threshold_us: float = 60.0
    gain_us: float = 80.0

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
        return EngineConfig(N=self.N, Ts=self.Ts, kernel=(self.target_rad,), Q=self.Q, **options)

    def as_dict(self) -> dict[str, Any]:
        engine = self.engine_config()
        return {
            "task": {
                "target_rad": self.target_rad,
                "N": self.N,
                "Ts": self.Ts,
                "durations_samples": list(self.grid["T"]),
            },
            "grid": {k: list(v) for k, v in self.grid.items()},
            "Q": self.Q,
            "dwell": engine.dwell,
            "modes": {
                "mode": self.mode,
                "forgetting": engine.forgetting,
                "on_switch": engine.on_switch,
                "observer_gain": engine.observer_gain,
            },
            "stimulation": {
                "channel": self.channel,
                "current_mA": self.current_mA,
                "frequency_hz": self.frequency_hz,
                "threshold_us": self.threshold_us,
                "gain_us": self.gain_us,
            },
            "hardware": (
                {"kind": "mock", "realtime": self.realtime}
                if self.hardware == "mock"
                else {"kind": "bench", "serial_url": self.serial_url, "realtime": True}
                if self.hardware == "bench"
                else {
                    "kind": "serial",
                    "serial_url": self.serial_url,
                    "can_interface": self.can_interface,
                    "can_channel": self.can_channel,
                }
            ),
        }


def build_session(
    store: Store,
    actor: Actor,
    patient_id: int,
    config: SessionConfig,
    patient: SimulatedPatient | None = None,
) -> SessionRunner:
    """A connected runner for `patient_id` (limits from the store), session recorded."""
    recorder = StoreRecorder(store, actor, patient_id)
    limits = recorder.limits()
    engine_config = config.engine_config()
    bank = CandidateBank.from_grid(config.grid)
    engine = EmmilcEngine(bank, engine_config)
    intention = None
    if config.hardware in ("mock", "bench"):
        if patient is None:
            sc = builtin("paper")
            patient = SimulatedPatient(sc.patient, config.N, config.Ts, (config.target_rad,))
        settings = MockArmSettings(channels=(config.channel,))
        if config.hardware == "bench":
            if not config.serial_url:
                raise ValueError("a bench rig needs the stimulator's serial port")
            rig: Rig = open_bench_rig(config.serial_url, patient, settings)
        else:
            rig = open_mock_rig(patient, realtime=config.realtime, settings=settings)
        intention = patient.intention
    elif config.hardware == "serial":
        if not config.serial_url:
            raise ValueError("a serial rig needs the stimulator's serial port")
        rig = open_hardware_rig(config.serial_url, config.can_interface, config.can_channel)
    else:
        raise ValueError(
            f"hardware must be 'mock', 'serial' or 'bench', got {config.hardware!r}"
        )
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
        SessionSettings(period_s=config.Ts, frequency_hz=config.frequency_hz),
        intention=intention,
    )
    try:
        runner.connect()
        runner.start(config.as_dict() | {"rig": rig.description})
    except BaseException:
        rig.close()
        raise
    return runner
