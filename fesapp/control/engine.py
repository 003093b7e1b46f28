"""The EMMILC engine (emmilc.md section 6): one object, one call per trial.

`update(u_applied, y_measured)` after trial k adds the residual increments of all candidates,
updates the switching signal with dwell, and prepares trial k+1: the selected controller's
reference `B_q r~`, its feed-forward, the nominal next input, and a `TrialStepper` that the
real-time loop runs sample by sample. In clinical mode (`config.clinical`) the selection
and the model come from the clinical estimator (fesapp.control.clinical) instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.clinical import ClinicalEstimate, ClinicalState, ClinicalStep
from fesapp.control.clinical.checks import Schedule, plan
from fesapp.control.config import EngineConfig
from fesapp.control.noilc import (
    CheckStepper,
    Observer,
    RiccatiGains,
    TrialStepper,
    check_observer,
    feedforward,
    hold_tail,
    nominal_increment,
    riccati_gains,
)
from fesapp.control.plant import CandidateParams
from fesapp.control.qfilter import lowpass
from fesapp.control.reference import minimum_jerk
from fesapp.control.residuals import ResidualBank
from fesapp.control.switching import Selection, select


@dataclass(frozen=True)
class TrialUpdate:
    """What the engine decided after trial k (signals are (N, channels) arrays). The fields
    are the paper mode's; `clinical` holds what the clinical mode adds (None in paper mode)."""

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
    clinical: ClinicalEstimate | None = None

    @property
    def estimate(self) -> CandidateParams | None:
        """The refined model (clinical mode with the fit; else None)."""
        return None if self.clinical is None else self.clinical.estimate

    @property
    def k_estimate(self) -> float | None:
        """The patient's voluntary effort k as estimated continuously (None in paper mode)."""
        c = self.clinical
        if c is None:
            return None
        if c.k_shown is not None:
            return c.k_shown
        return None if c.estimate is None else float(c.estimate.k)

    @property
    def model(self) -> CandidateParams:
        """The parameters the controller of the next trial is built on."""
        return self.params if self.estimate is None else self.estimate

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
    nominal: np.ndarray  # u_prev + L e: the next input if the patient behaves as the model
    assistance: float = 1.0  # below 1: the coming trial is a check trial (applies this x nominal)


class EmmilcEngine:
    """Estimation-based multiple-model ILC over a candidate bank."""

    def __init__(
        self, bank: CandidateBank, config: EngineConfig, residual_bank: ResidualBank | None = None
    ) -> None:
        self.bank, self.config = bank, config
        p = config.paper
        self.residual_bank = residual_bank or ResidualBank(
            bank, p.N, p.Ts, np.array(p.kernel), p.channels
        )
        if (self.residual_bank.N, self.residual_bank.Ts) != (p.N, p.Ts):
            raise ValueError("the residual bank was built for another N or Ts")
        self.kernel = np.array(p.kernel, dtype=float)
        self.O = p.observer_matrix()
        if self.O is not None:
            check_observer(self.residual_bank.plants, self.O)
        self._gains: dict[int, tuple[RiccatiGains, Observer]] = {}
        self.trial = 0
        self.residuals = np.zeros(len(bank))
        self.selection: Selection | None = None
        self._prepared: _Prepared | None = None
        self._learning: tuple[np.ndarray, np.ndarray] | None = None  # last ordinary trial's u, y
        self._stimulated = False  # any trial so far had stimulation (g has been measured)
        c = config.clinical
        self._checks = None if c is None else c.check_policy()
        self._schedule = None if self._checks is None else Schedule(wait=self._checks.after)
        self.clinical = None
        if c is not None:
            self.clinical = ClinicalState(
                c, bank, N=p.N, Ts=p.Ts, kernel=self.kernel, Q=p.Q, dwell=p.dwell, O=self.O
            )

    def controller(self, d: int) -> tuple[RiccatiGains, Observer]:
        """Riccati gains and observer of distinct dynamics d, computed on first use."""
        if d not in self._gains:
            plant = self.residual_bank.plants[d]
            self._gains[d] = (
                riccati_gains(plant, self.config.paper.N, self.config.paper.Q),
                Observer(plant, self.config.paper.N, self.O),
            )
        return self._gains[d]

    def next_input(self) -> np.ndarray:
        """The nominal input of the coming trial: zero before the first update (voluntary only)."""
        if self._prepared is None:
            return np.zeros((self.config.N, self.config.channels))
        return self._prepared.assistance * self._prepared.nominal

    @property
    def next_is_check(self) -> bool:
        """The coming trial is a check trial (a fraction of the learned input, open loop)."""
        return self._prepared is not None and self._prepared.assistance < 1.0

    def stepper(self) -> TrialStepper | None:
        """The sample-by-sample controller of the coming trial; None for trial 1 (u = 0)."""
        p = self._prepared
        if p is None:
            return None
        if p.assistance < 1.0:
            return CheckStepper(p.nominal, p.assistance)
        return TrialStepper(
            p.gains, p.u_prev, p.xhat_prev, p.ff, p.voluntary, self.O, planned=p.nominal
        )

    def update(
        self, u_applied: np.ndarray, y: np.ndarray, stimulated: bool | None = None
    ) -> TrialUpdate:
        """Process trial k = self.trial + 1 from its applied input and measured output.
        `stimulated`: whether the muscle was stimulated (None: any non-zero input). A joint of
        the multi-joint controller gets a virtual input (its stimulation plus the decoupled
        coupling) that is not zero on a voluntary trial: the stimulation's gain and delay are
        only learnt from trials that stimulated."""
        c, cc = self.config.paper, self.config.clinical
        u = np.asarray(u_applied, dtype=float).reshape(c.N, c.channels)
        y = np.asarray(y, dtype=float).reshape(c.N, c.channels)
        if not (np.isfinite(u).all() and np.isfinite(y).all()):
            raise ValueError("the trial's input or output contains NaN or infinity")
        k = self.trial + 1
        stim = bool(np.any(u)) if stimulated is None else bool(stimulated)
        was_check = self.next_is_check
        assistance = 1.0 if self._prepared is None else self._prepared.assistance
        # A check trial teaches the estimator, not the learning: the input of the next trial
        # builds on the last ordinary trial's input and error, as if the check had not run.
        u_learn, y_learn = self._learning if was_check and self._learning else (u, y)
        inc = self.residual_bank.increments(u, y)
        step: ClinicalStep | None = None
        estimate = None
        if self.clinical is None:
            residuals = c.forgetting * self.residuals + inc
            selection = select(k, residuals, self.selection, c.dwell)
        else:
            step = self.clinical.step(
                k, u, y, inc, self.selection, check=was_check, stimulated=stim
            )
            residuals, selection, estimate = step.residuals, step.selection, step.estimate
        q = selection.q
        params = self.bank[q]
        model = params if estimate is None else estimate
        d = 0 if step is None else step.delay  # the model's input delay [samples]
        if estimate is None:
            gains, observer = self.controller(int(self.bank.dyn_index[q]))
        else:
            gains, observer = self.clinical.controller(estimate, d)
        reference = minimum_jerk(self.kernel, model.T, c.N)
        voluntary = model.k * reference  # H_q r~
        if d:
            # The controller's plant delays its whole input by d samples (noilc.delayed_plant)
            # and the voluntary effort is not delayed: it enters d samples early, H_q r~(t + d)
            # (the first d samples of H_q r~, below 1e-3 of r~ k, are left out of the model's
            # voluntary motion; the learning does not depend on them).
            voluntary = model.k * minimum_jerk(self.kernel, model.T, c.N + d)[d:]
        e = reference - y_learn
        reset = self.selection is None or (selection.switched and c.on_switch == "reset")
        if reset:
            x_voluntary = observer.states(voluntary)  # the model's motion from voluntary effort
            u_prev = np.zeros_like(u)
            xhat_prev = x_voluntary  # a virtual trial with u = 0: no measurement to observe
        else:
            u_prev = u_learn
            x_voluntary, xhat_prev = observer.states_pair(voluntary, voluntary + u_learn, y_learn)
        ff = feedforward(gains, e)
        nominal = u_prev + nominal_increment(gains, ff)
        if d:
            # the last d + 1 inputs reach no output of the trial (gains 0): held, not left stale
            nominal = hold_tail(nominal, d)
            u_prev = np.concatenate([u_prev[: c.N - d - 1], nominal[c.N - d - 1 :]])
        if cc is not None and cc.q_filter_hz is not None:
            # Robust ILC: the next input is Q (u_k + L e_k). The trial then runs the plan as if
            # it were a previous trial with no error: u_prev = plan, the model's states under
            # it, no feedforward; the NOILC feedback still acts on what the rig clamps.
            nominal = lowpass(nominal, cc.q_filter_hz, c.Ts)
            u_prev, ff = nominal, np.zeros_like(ff)
            xhat_prev = observer.states(voluntary + nominal)
        next_assistance, schedule = 1.0, self._schedule
        if self._checks is not None:
            state, done = self.clinical, step
            next_assistance, schedule = plan(
                self._checks, schedule, done.report, done.change, k, was_check,
                lambda: state.predicted_check_se(done, u_learn, y_learn, nominal),
            )  # fmt: skip
        self._prepared = _Prepared(
            gains, observer, u_prev, xhat_prev, ff, voluntary, nominal, next_assistance
        )
        # Commit the state only once everything above succeeded.
        self.trial, self.residuals, self.selection = k, residuals, selection
        self._schedule = schedule
        if not was_check:
            self._learning = (u, y)
        self._stimulated = self._stimulated or stim
        clinical = None
        if step is not None:
            self.clinical.commit(step)
            report = step.report
            clinical = ClinicalEstimate(
                estimate=estimate,
                change_detected=step.change,
                k_shown=report.k,
                k_se=report.se,
                k_uncertain=report.uncertain,
                k_measured_trial=report.measured_trial,
                was_check=was_check,
                assistance=assistance,
                next_check=next_assistance < 1.0,
                next_assistance=next_assistance,
                gain=step.gain if cc.fit_gain and self._stimulated else None,
                delay_s=step.delay * c.Ts,
            )
        C = gains.plant.C
        return TrialUpdate(
            trial=k,
            increments=inc,
            residuals=residuals.copy(),
            selection=selection,
            params=params,
            reference=reference,
            voluntary_output=x_voluntary @ C.T,
            error_reference=float(np.linalg.norm(reference - y)),
            next_input=self.next_input(),
            memory_reset=reset,
            ranking=np.argsort(residuals, kind="stable"),
            clinical=clinical,
        )
