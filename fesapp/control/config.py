"""The engine's configuration: the paper's eight parameters (`PaperConfig`) and, in clinical
mode only, the clinical estimator's (`fesapp.control.clinical.ClinicalConfig`).

The mode is which configs an `EngineConfig` holds: `EngineConfig(paper)` is the paper's EMMILC
(emmilc.md sections 3-6), `EngineConfig(paper, clinical)` the clinical mode. `engine_config`
builds one from flat options with an explicit `mode` (the shape scenario files, the CLI and the
tests use); `record` gives the flat view the session record and the simulation's JSON store.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from fesapp.control.clinical.config import ClinicalConfig

ON_SWITCH = ("reset", "carry")
MODE_NAMES = ("paper", "clinical")


@dataclass(frozen=True)
class PaperConfig:
    """The paper's parameters (emmilc.md); the defaults are the paper's."""

    N: int = 400  # samples per trial
    Ts: float = 0.01  # sample period [s]
    kernel: tuple[float, ...] = (2.0,)  # the motion kernel r~, one target per channel [rad]
    Q: float = 10.0  # NOILC tracking weight
    dwell: int = 1  # Delta: trials between switches
    on_switch: str = "reset"  # the new controller's memory: "reset" (paper) or "carry"
    forgetting: float = 1.0  # residual forgetting lambda (1: the paper's cumulative residual)
    observer_gain: tuple[float, ...] | None = None  # O for one joint's state [angle, rate]

    def __post_init__(self) -> None:
        if int(self.N) != self.N or self.N < 2:
            raise ValueError(f"trial length N must be a whole number >= 2, got {self.N!r}")
        if not self.Ts > 0:
            raise ValueError(f"sample period Ts must be positive, got {self.Ts!r}")
        if not self.kernel:
            raise ValueError("the motion kernel needs at least one channel")
        if not (np.isfinite(self.Q) and self.Q > 0):
            raise ValueError(f"Q must be a positive number, got {self.Q!r}")
        if int(self.dwell) != self.dwell or self.dwell < 1:
            raise ValueError(f"dwell must be a whole number of trials >= 1, got {self.dwell!r}")
        if self.on_switch not in ON_SWITCH:
            raise ValueError(f"on_switch must be one of {ON_SWITCH}, got {self.on_switch!r}")
        if not 0 < self.forgetting <= 1:
            raise ValueError(f"forgetting lambda must be in (0, 1], got {self.forgetting!r}")
        if self.observer_gain is not None:
            if len(self.observer_gain) != 2:
                raise ValueError("observer_gain O must have 2 entries (angle, rate) per joint")
            if not all(np.isfinite(v) for v in self.observer_gain):
                raise ValueError(f"observer_gain O must be finite, got {self.observer_gain!r}")

    @property
    def channels(self) -> int:
        return len(self.kernel)

    def observer_matrix(self) -> np.ndarray | None:
        if self.observer_gain is None or not any(self.observer_gain):
            return None
        O1 = np.asarray(self.observer_gain, dtype=float).reshape(2, 1)
        return np.kron(np.eye(self.channels), O1)


@dataclass(frozen=True)
class EngineConfig:
    """Everything that defines the controller's behaviour: the paper's parameters and, in
    clinical mode, the clinical estimator's."""

    paper: PaperConfig = PaperConfig()
    clinical: ClinicalConfig | None = None

    def __post_init__(self) -> None:
        q = None if self.clinical is None else self.clinical.q_filter_hz
        if q is not None and not (np.isfinite(q) and 0 < q < 0.5 / self.paper.Ts):
            raise ValueError(
                f"q_filter_hz must be a frequency in (0, {0.5 / self.paper.Ts:g}) Hz (below half "
                f"the sample rate), got {q!r}"
            )

    @property
    def mode(self) -> str:
        return "paper" if self.clinical is None else "clinical"

    # The trial's shape, read everywhere a trial is set up.
    @property
    def N(self) -> int:
        return self.paper.N

    @property
    def Ts(self) -> float:
        return self.paper.Ts

    @property
    def kernel(self) -> tuple[float, ...]:
        return self.paper.kernel

    @property
    def channels(self) -> int:
        return self.paper.channels


_PAPER_KEYS = frozenset(f.name for f in fields(PaperConfig))
_CLINICAL_KEYS = frozenset(f.name for f in fields(ClinicalConfig))
_OPTIONAL = frozenset(
    ("observer_gain", "window", "change_ratio", "check_after", "drift_score", "q_filter_hz")
)

# The modes as options for `engine_config` / `with_options`. The clinical mode (docs/control.md)
# carries the input over a switch (no error spike of a reset) and runs the clinical
# estimator with ClinicalConfig's defaults (memory of the first 5 and the last 20 trials since
# the last change, a change test, a 20 % hysteresis margin, the continuous fit of theta and g,
# the drift test, check trials every 10 trials without a measurement of k).
PAPER_MODE: dict[str, object] = {
    "mode": "paper",
    "forgetting": 1.0,
    "on_switch": "reset",
    "dwell": 1,
}
CLINICAL_MODE: dict[str, object] = {
    "mode": "clinical",
    "forgetting": 1.0,
    "on_switch": "carry",
    "dwell": 1,
}


def engine_config(mode: str = "paper", **options: Any) -> EngineConfig:
    """An EngineConfig from flat options: each goes to PaperConfig or ClinicalConfig by name;
    a clinical option in paper mode is refused."""
    return with_options(EngineConfig(), mode=mode, **options)


def with_options(config: EngineConfig, **changes: Any) -> EngineConfig:
    """The configuration with some options changed (validated again); None leaves an option as
    it is, except for an optional setting (observer_gain, window, change_ratio, check_after,
    drift_score, q_filter_hz), which None turns off. `mode` switches the mode ("clinical"
    starts from ClinicalConfig's defaults)."""
    changes = {k: v for k, v in changes.items() if v is not None or k in _OPTIONAL}
    mode = changes.pop("mode", config.mode)
    if mode not in MODE_NAMES:
        raise ValueError(f"mode must be one of {MODE_NAMES}, got {mode!r}")
    unknown = sorted(set(changes) - _PAPER_KEYS - _CLINICAL_KEYS)
    if unknown:
        raise ValueError(f"unknown engine option(s) {', '.join(unknown)}")
    clinical = {k: v for k, v in changes.items() if k in _CLINICAL_KEYS}
    paper = replace(config.paper, **{k: v for k, v in changes.items() if k in _PAPER_KEYS})
    if mode == "paper":
        if clinical:
            raise ValueError(
                f"{', '.join(sorted(clinical))}: clinical-mode option(s), not in paper mode"
            )
        return EngineConfig(paper)
    return EngineConfig(paper, replace(config.clinical or ClinicalConfig(), **clinical))


# What a paper-mode record shows for the clinical options: switched off.
_CLINICAL_OFF: dict[str, Any] = {
    "hysteresis": 0.0,
    "window": None,
    "change_ratio": None,
    "refine": False,
    "check_after": None,
    "check_assistance": 0.7,
    "drift_score": None,
    "fit_gain": False,
    "noise_floor": 0.005,
    "q_filter_hz": None,
    "drift_guard": False,
}


def record(config: EngineConfig) -> dict[str, Any]:
    """The flat view of a configuration that session records and the simulation's JSON have
    always stored (one key per option; a paper-mode record shows the clinical options off)."""
    c = config.clinical
    out: dict[str, Any] = {f.name: getattr(config.paper, f.name) for f in fields(PaperConfig)}
    out |= {k: (v if c is None else getattr(c, k)) for k, v in _CLINICAL_OFF.items()}
    return out
