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
    CheckStepper,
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
    # Clinical options (not in the paper; the defaults switch them off, see fesapp.control.clinical)
    hysteresis: float = 0.0  # a challenger must beat the selected residual by this fraction
    window: int | None = None  # memory: the last `window` trials since the last change (+ first 5)
    change_ratio: float | None = None  # change detector: new trial's error / its usual level
    refine: bool = False  # fit (zeta, omega, k, T) continuously around the selected candidate
    # Check trials (fesapp.control.checks): with the k shown unmeasured for `check_after` trials,
    # one trial applies `check_assistance` times the learned input so that k is measured again.
    check_after: int | None = None
    check_assistance: float = 0.7  # the lowest fraction a check trial may apply
    # Drift test (fesapp.control.clinical): cut the memory where refitting its newer trials
    # alone would lower their error by more than this many noise variances (a score test).
    drift_score: float | None = None
    # Fit the stimulation's effectiveness g with the patient (fesapp.control.refine): how much
    # muscle input one unit of the calibrated stimulation map delivers (ramp error, fatigue).
    fit_gain: bool = False
    # The clinical estimator's floor on the output error it treats as noise [rad]: no change
    # test fires and no standard error shrinks below it. 0.005 rad (0.3 degrees) suits the
    # simulated arm; a rig's own mismatch with the model (pulses at the stimulation frequency,
    # encoder steps, a real arm's nonlinearity) is larger, and a session sets its own.
    noise_floor: float = 0.005
    # Robust ILC (fesapp.control.qfilter): the next input is low-passed at this frequency [Hz]
    # so that what the model gets wrong in phase (pulsed stimulation, delays) is not learned.
    q_filter_hz: float | None = None
    # Drift test on a rig: a cut must leave trials that determine k by themselves (see
    # ClinicalState._drift_cut: a rig's mismatch repeats from trial to trial, not white noise).
    drift_guard: bool = False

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
        if not (np.isfinite(self.hysteresis) and 0 <= self.hysteresis < 1):
            raise ValueError(f"hysteresis must be in [0, 1), got {self.hysteresis!r}")
        if self.window is not None and (int(self.window) != self.window or self.window < 1):
            raise ValueError(f"window must be a whole number of trials >= 1, got {self.window!r}")
        if self.change_ratio is not None and not (
            np.isfinite(self.change_ratio) and self.change_ratio > 1
        ):
            raise ValueError(f"change_ratio must be a number > 1, got {self.change_ratio!r}")
        if self.check_after is not None:
            if not self.refine:
                raise ValueError("check trials (check_after) need the continuous fit (refine)")
            self.check_policy()  # validates check_after and check_assistance
        if self.drift_score is not None:
            if not self.refine:
                raise ValueError("the drift test (drift_score) needs the continuous fit (refine)")
            if not (np.isfinite(self.drift_score) and self.drift_score > 0):
                raise ValueError(f"drift_score must be a positive number, got {self.drift_score!r}")
        if not (np.isfinite(self.noise_floor) and 0 < self.noise_floor < 0.5):
            raise ValueError(
                f"noise_floor must be a positive angle below 0.5 rad, got {self.noise_floor!r}"
            )
        if self.q_filter_hz is not None and not (
            np.isfinite(self.q_filter_hz) and 0 < self.q_filter_hz < 0.5 / self.Ts
        ):
            raise ValueError(
                f"q_filter_hz must be a frequency in (0, {0.5 / self.Ts:g}) Hz (below half the "
                f"sample rate), got {self.q_filter_hz!r}"
            )
        if self.fit_gain and not self.refine:
            raise ValueError("fitting the stimulation's effectiveness (fit_gain) needs refine")

    def check_policy(self):
        """The check-trial policy, or None when check trials are off."""
        if self.check_after is None:
            return None
        from fesapp.control.checks import CheckPolicy

        return CheckPolicy(self.check_after, self.check_assistance)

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
    # Clinical mode only: the refined model the controller uses (params is the bank's candidate
    # nearest to it in residual), and whether a change of the patient was detected this trial.
    estimate: CandidateParams | None = None
    change_detected: bool = False
    # Clinical mode only: the k shown to the therapist (from the trials that agree about it,
    # fesapp.control.clinical.KReport), its standard error from the fit's Fisher information,
    # whether it is uncertain (standard error above 0.05, or k on the fit's bound), and the
    # newest trial whose data (with the later ones) still determine it.
    k_shown: float | None = None
    k_se: float | None = None
    k_uncertain: bool | None = None
    k_measured_trial: int | None = None
    # Check trials (clinical mode, fesapp.control.checks): whether trial k was one and the
    # fraction of the learned input it applied; the same for the coming trial k+1.
    was_check: bool = False
    assistance: float = 1.0
    next_check: bool = False
    next_assistance: float = 1.0
    # Clinical mode with fit_gain: the stimulation's effectiveness g the fit found (1: the
    # stimulation map as calibrated; below 1, e.g. fatigue: less movement per unit of input);
    # None until a trial with stimulation has measured it.
    gain: float | None = None

    @property
    def k_estimate(self) -> float | None:
        """The patient's voluntary effort k as estimated continuously (None in paper mode)."""
        if self.k_shown is not None:
            return self.k_shown
        return None if self.estimate is None else float(self.estimate.k)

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


def _clinical(c: EngineConfig) -> bool:
    return bool(c.refine or c.window or c.change_ratio or c.hysteresis)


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
        self._checks = config.check_policy()
        self._learning: tuple[np.ndarray, np.ndarray] | None = None  # last ordinary trial's u, y
        self._stimulated = False  # any trial so far had stimulation (g has been measured)
        self._schedule = None  # fesapp.control.checks.Schedule, with check trials on
        if self._checks is not None:
            from fesapp.control.checks import Schedule

            self._schedule = Schedule(wait=self._checks.after)
        self.clinical = None
        if _clinical(config) or self._O is not None:
            # Imported here: paper mode needs none of the clinical fit (startup time).
            from fesapp.control.clinical import ClinicalState, check_observer

            self.clinical = ClinicalState(self) if _clinical(config) else None
            if self._O is not None:
                check_observer(self.residual_bank.plants, self._O)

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
            p.gains, p.u_prev, p.xhat_prev, p.ff, p.voluntary, self._O, planned=p.nominal
        )

    def update(self, u_applied: np.ndarray, y: np.ndarray) -> TrialUpdate:
        """Process trial k = self.trial + 1 from its applied input and measured output."""
        c = self.config
        u = np.asarray(u_applied, dtype=float).reshape(c.N, c.channels)
        y = np.asarray(y, dtype=float).reshape(c.N, c.channels)
        if not (np.isfinite(u).all() and np.isfinite(y).all()):
            raise ValueError("the trial's input or output contains NaN or infinity")
        k = self.trial + 1
        was_check = self.next_is_check
        assistance = 1.0 if self._prepared is None else self._prepared.assistance
        # A check trial teaches the estimator, not the learning: the input of the next trial
        # builds on the last ordinary trial's input and error, as if the check had not run.
        u_learn, y_learn = self._learning if was_check and self._learning else (u, y)
        inc = self.residual_bank.increments(u, y)
        estimate, change = None, False
        if self.clinical is None:
            residuals = c.forgetting * self.residuals + inc
            selection = select(k, residuals, self.selection, c.dwell)
        else:
            step = self.clinical.step(k, u, y, inc, check=was_check)
            residuals, selection, estimate, change = (
                step.residuals,
                step.selection,
                step.estimate,
                step.change,
            )
        q = selection.q
        params = self.bank[q]
        model = params if estimate is None else estimate
        if estimate is None:
            gains, observer = self.controller(int(self.bank.dyn_index[q]))
        else:
            gains, observer = self.clinical.controller(estimate)
        reference = minimum_jerk(self.kernel, model.T, c.N)
        voluntary = model.k * reference  # H_q r~
        e = reference - y_learn
        reset = self.selection is None or (selection.switched and c.on_switch == "reset")
        x_voluntary = observer.states(voluntary)  # the model's motion from voluntary effort only
        if reset:
            u_prev = np.zeros_like(u)
            xhat_prev = x_voluntary  # a virtual trial with u = 0: no measurement to observe
        else:
            u_prev = u_learn
            xhat_prev = observer.states(voluntary + u_learn, y_learn)
        ff = feedforward(gains, e)
        nominal = u_prev + nominal_increment(gains, ff)
        if c.q_filter_hz is not None:
            from fesapp.control.qfilter import lowpass

            # Robust ILC: the next input is Q (u_k + L e_k). The trial then runs the plan as if
            # it were a previous trial with no error: u_prev = plan, the model's states under
            # it, no feedforward; the NOILC feedback still acts on what the rig clamps.
            nominal = lowpass(nominal, c.q_filter_hz, c.Ts)
            u_prev, ff = nominal, np.zeros_like(ff)
            xhat_prev = observer.states(voluntary + nominal)
        next_assistance, schedule = 1.0, self._schedule
        if self._checks is not None:
            from fesapp.control.checks import plan

            next_assistance, schedule = plan(
                self._checks, schedule, self.clinical, step, k, was_check, u_learn, y_learn, nominal
            )
        self._prepared = _Prepared(
            gains, observer, u_prev, xhat_prev, ff, voluntary, nominal, next_assistance
        )
        # Commit the state only once everything above succeeded.
        self.trial, self.residuals, self.selection = k, residuals, selection
        self._schedule = schedule
        if not was_check:
            self._learning = (u, y)
        self._stimulated = self._stimulated or bool(np.any(u))
        if self.clinical is not None:
            self.clinical.commit(step)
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
            estimate=estimate,
            change_detected=change,
            **({} if self.clinical is None else _k_fields(step.report)),
            gain=step.gain if c.fit_gain and self.clinical and self._stimulated else None,
            was_check=was_check,
            assistance=assistance,
            next_check=next_assistance < 1.0,
            next_assistance=next_assistance,
        )


def _k_fields(report) -> dict:
    return {
        "k_shown": report.k,
        "k_se": report.se,
        "k_uncertain": report.uncertain,
        "k_measured_trial": report.measured_trial,
    }


# The clinical mode (docs/control.md): carry the input over a switch (no error spike of a
# reset), residual memory (the first 5 and the last 20 trials since the last change) that
# restarts when a change of the patient is detected, a 20% hysteresis margin on the bank's
# selection, and the continuous refinement of (zeta, omega, k, T) that the controller and the
# therapist's k use (fesapp.control.clinical).
CLINICAL_MODE: dict[str, object] = {
    "forgetting": 1.0,
    "on_switch": "carry",
    "dwell": 1,
    "hysteresis": 0.2,
    "window": 20,
    "change_ratio": 2.0,
    "refine": True,
    "check_after": 10,
    "check_assistance": 0.7,
    "drift_score": 25.0,
    "fit_gain": True,
}
PAPER_MODE: dict[str, object] = {"forgetting": 1.0, "on_switch": "reset", "dwell": 1}
