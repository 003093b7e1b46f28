"""The EMMILC engine (emmilc.md section 6): one object, one call per trial.

`update(u_applied, y_measured)` after trial k adds the residual increments of all candidates,
updates the switching signal with dwell, and prepares trial k+1: the selected controller's
reference `B_q r~`, its feed-forward, the nominal next input, and a `TrialStepper` that the
real-time loop runs sample by sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.noilc import (
    Observer,
    RiccatiGains,
    TrialStepper,
    feedforward,
    nominal_increment,
    riccati_gains,
)
from fesapp.control.plant import CandidateParams
from fesapp.control.reference import minimum_jerk
from fesapp.control.residuals import ResidualBank
from fesapp.control.switching import Selection, select

ON_SWITCH = ("reset", "carry")


@dataclass(frozen=True)
class EngineConfig:
    """Everything that defines the controller's behaviour; the defaults are the paper's."""

    N: int = 400
    Ts: float = 0.01
    kernel: tuple[float, ...] = (2.0,)
    Q: float = 10.0
    dwell: int = 1
    on_switch: str = "reset"
    forgetting: float = 1.0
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
        if self.observer_gain is not None and len(self.observer_gain) != 2:
            raise ValueError("observer_gain O must have 2 entries (angle, rate) per joint")

    @property
    def channels(self) -> int:
        return len(self.kernel)

    def observer_matrix(self) -> np.ndarray | None:
        if self.observer_gain is None or not any(self.observer_gain):
            return None
        O1 = np.asarray(self.observer_gain, dtype=float).reshape(2, 1)
        return np.kron(np.eye(self.channels), O1)


@dataclass(frozen=True)
class TrialUpdate:
    """What the engine decided after trial k (signals are (N, channels) arrays)."""

    trial: int
    increments: np.ndarray
    residuals: np.ndarray
    selection: Selection
    params: CandidateParams
    reference: np.ndarray  # B_q r~: the reference selected after trial k
    voluntary_output: np.ndarray  # G_q H_q r~: the selected model's estimate of voluntary motion
    error_reference: float  # ||B_q r~ - y_k||
    next_input: np.ndarray  # u_{k+1} if the patient behaves as model q (equals u_k + L_q e_k)
    memory_reset: bool  # the controller started from u = 0 (first selection, or reset switch)
    ranking: np.ndarray = field(repr=False)  # candidate indices by increasing residual

    @property
    def switched(self) -> bool:
        return self.selection.switched

    @property
    def index(self) -> int:
        return self.selection.q


@dataclass
class _Prepared:
    gains: RiccatiGains
    observer: Observer
    u_prev: np.ndarray
    xhat_prev: np.ndarray
    ff: np.ndarray
    voluntary: np.ndarray


class EmmilcEngine:
    """Estimation-based multiple-model ILC over a candidate bank."""

    def __init__(
        self, bank: CandidateBank, config: EngineConfig, residual_bank: ResidualBank | None = None
    ) -> None:
        self.bank, self.config = bank, config
        c = config
        self.residual_bank = residual_bank or ResidualBank(
            bank, c.N, c.Ts, np.array(c.kernel), c.channels
        )
        if (self.residual_bank.N, self.residual_bank.Ts) != (c.N, c.Ts):
            raise ValueError("the residual bank was built for another N or Ts")
        self.kernel = np.array(c.kernel, dtype=float)
        self._O = c.observer_matrix()
        self._gains: dict[int, tuple[RiccatiGains, Observer]] = {}
        self.trial = 0
        self.residuals = np.zeros(len(bank))
        self.selection: Selection | None = None
        self._prepared: _Prepared | None = None

    def controller(self, d: int) -> tuple[RiccatiGains, Observer]:
        """Riccati gains and observer of distinct dynamics d, computed on first use."""
        if d not in self._gains:
            plant = self.residual_bank.plants[d]
            self._gains[d] = (
                riccati_gains(plant, self.config.N, self.config.Q),
                Observer(plant, self.config.N, self._O),
            )
        return self._gains[d]

    def next_input(self) -> np.ndarray:
        """The nominal input of the coming trial: zero before the first update (voluntary only)."""
        if self._prepared is None:
            return np.zeros((self.config.N, self.config.channels))
        p = self._prepared
        return p.u_prev + nominal_increment(p.gains, p.ff)

    def stepper(self) -> TrialStepper | None:
        """The sample-by-sample controller of the coming trial; None for trial 1 (u = 0)."""
        p = self._prepared
        if p is None:
            return None
        return TrialStepper(p.gains, p.u_prev, p.xhat_prev, p.ff, p.voluntary, self._O)

    def update(self, u_applied: np.ndarray, y: np.ndarray) -> TrialUpdate:
        """Process trial k = self.trial + 1 from its applied input and measured output."""
        c = self.config
        u = np.asarray(u_applied, dtype=float).reshape(c.N, c.channels)
        y = np.asarray(y, dtype=float).reshape(c.N, c.channels)
        if not (np.isfinite(u).all() and np.isfinite(y).all()):
            raise ValueError("the trial's input or output contains NaN or infinity")
        k = self.trial + 1
        inc = self.residual_bank.increments(u, y)
        residuals = c.forgetting * self.residuals + inc
        selection = select(k, residuals, self.selection, c.dwell)
        q = selection.q
        params = self.bank[q]
        gains, observer = self.controller(int(self.bank.dyn_index[q]))
        reference = minimum_jerk(self.kernel, params.T, c.N)
        voluntary = params.k * reference  # H_q r~
        e = reference - y
        reset = self.selection is None or (selection.switched and c.on_switch == "reset")
        x_voluntary = observer.states(voluntary)  # the model's motion from voluntary effort only
        if reset:
            u_prev = np.zeros_like(u)
            xhat_prev = x_voluntary  # a virtual trial with u = 0: no measurement to observe
        else:
            u_prev = u
            xhat_prev = observer.states(voluntary + u, y)
        ff = feedforward(gains, e)
        self._prepared = _Prepared(gains, observer, u_prev, xhat_prev, ff, voluntary)
        # Commit the state only once everything above succeeded.
        self.trial, self.residuals, self.selection = k, residuals, selection
        C = gains.plant.C
        return TrialUpdate(
            trial=k,
            increments=inc,
            residuals=residuals.copy(),
            selection=selection,
            params=params,
            reference=reference,
            voluntary_output=x_voluntary @ C.T,
            error_reference=float(np.linalg.norm(e)),
            next_input=self.next_input(),
            memory_reset=reset,
            ranking=np.argsort(residuals, kind="stable"),
        )


# The clinical mode's defaults, chosen from `fesapp simulate --compare` and a sweep over three
# patient schedules with and without measurement noise (see the README): carrying the input over
# a switch removes the error spikes of a reset, forgetting (lambda 0.5) lets the bank notice
# fatigue within a few trials, and a dwell of 3 trials halves the number of switches a patient
# feels for about the same error.
CLINICAL_MODE: dict[str, object] = {"forgetting": 0.5, "on_switch": "carry", "dwell": 3}
PAPER_MODE: dict[str, object] = {"forgetting": 1.0, "on_switch": "reset", "dwell": 1}
