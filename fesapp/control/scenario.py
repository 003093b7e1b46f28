"""Simulated sessions: the EMMILC engine against a simulated patient, trial after trial.

The trial loop here is the same shape as the rig's real-time loop: at each sample read the
angle, ask the stepper for u(t), apply it, tell the stepper what was applied. No IO: scenario
files are read by the caller (`load_scenario` takes the parsed JSON).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.engine import EmmilcEngine, EngineConfig, TrialUpdate
from fesapp.control.patient import SimulatedPatient, parse_schedule


@dataclass(frozen=True)
class Scenario:
    name: str
    config: EngineConfig
    grid: Mapping[str, list[float]]
    patient: tuple
    trials: int

    def bank(self) -> CandidateBank:
        return CandidateBank.from_grid(self.grid)

    def simulated_patient(self) -> SimulatedPatient:
        c = self.config
        return SimulatedPatient(self.patient, c.N, c.Ts, c.kernel)


def load_scenario(data: Mapping[str, Any]) -> Scenario:
    """A scenario from its JSON object (see fesapp/scenarios/paper.json)."""
    try:
        config = EngineConfig(
            N=int(data["N"]),
            Ts=float(data["Ts"]),
            kernel=tuple(float(v) for v in data["kernel"]),
            Q=float(data.get("Q", 10.0)),
        )
        return Scenario(
            str(data.get("name", "custom")),
            config,
            dict(data["grid"]),
            parse_schedule(data["patient"]),
            int(data.get("trials", 40)),
        )
    except KeyError as exc:
        raise ValueError(f"scenario lacks the key {exc}") from exc


@dataclass(frozen=True)
class TrialRecord:
    """One simulated trial: its signals and the engine's decision after it."""

    trial: int
    u: np.ndarray  # applied input (N, m)
    y: np.ndarray  # measured output (N, o)
    intention: np.ndarray  # B* r~ of this trial
    update: TrialUpdate
    error_intent: float  # ||B* r~ - y_k||

    def summary(self) -> dict[str, Any]:
        up = self.update
        return {
            "trial": self.trial,
            "index": up.index,
            "selected": up.params.as_dict(),
            "switched": up.switched,
            "error_reference": up.error_reference,
            "error_intent": self.error_intent,
        }


def run_trial(
    patient: SimulatedPatient, engine: EmmilcEngine, trial: int
) -> tuple[np.ndarray, np.ndarray]:
    """One trial, sample by sample: returns the applied input and measured output."""
    N, m = engine.config.N, engine.config.channels
    patient.begin_trial(trial)
    stepper = engine.stepper()
    u = np.zeros((N, m))
    y = np.empty((N, patient.channels))
    for t in range(N):
        y[t] = patient.output()
        if stepper is not None:
            u[t] = stepper.input(t)
            stepper.update(t, u[t], y[t])
        patient.step(u[t])
    return u, y


def simulate(
    scenario: Scenario,
    config: EngineConfig | None = None,
    trials: int | None = None,
    on_trial: Callable[[TrialRecord], None] | None = None,
    bank: CandidateBank | None = None,
    patient: SimulatedPatient | None = None,
) -> list[TrialRecord]:
    """Run the scenario (optionally with another engine configuration, bank or patient)."""
    config = config or scenario.config
    bank = bank or scenario.bank()
    engine = EmmilcEngine(bank, config)
    patient = patient or SimulatedPatient(scenario.patient, config.N, config.Ts, config.kernel)
    records = []
    for k in range(1, (trials or scenario.trials) + 1):
        u, y = run_trial(patient, engine, k)
        update = engine.update(u, y)
        intention = patient.intention(k)
        rec = TrialRecord(k, u, y, intention, update, float(np.linalg.norm(intention - y)))
        records.append(rec)
        if on_trial:
            on_trial(rec)
    return records


def with_options(config: EngineConfig, **changes: Any) -> EngineConfig:
    """The configuration with some options changed (validated again)."""
    return replace(config, **{k: v for k, v in changes.items() if v is not None})
