"""What the clinical estimator remembers and what it concludes after a trial (plain data)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fesapp.control.clinical.drift import Anchor
from fesapp.control.plant import CandidateParams
from fesapp.control.switching import Selection


class Trial(NamedTuple):
    """One trial in the estimator's memory: applied input, measured output (N, channels), the
    bank's residual increments inc_i of the trial, and its number k."""

    u: np.ndarray
    y: np.ndarray
    inc: np.ndarray
    k: int


@dataclass(frozen=True)
class KReport:
    """The patient's k as shown to the therapist, with what the data say about it."""

    k: float | None = None  # the fitted k (None without a fit)
    # its standard error as shown: the measurement's (the fit's Fisher information, a check's)
    # widened by the patient's walk since `measured_trial` (k_shown.aged, ClinicalConfig.k_walk)
    se: float | None = None
    # the standard error at the measurement itself (None: not aged, `se` is it)
    se_measured: float | None = None
    at_bound: bool = False  # the fit ran to its bound: a bound, not a measurement
    # the newest trial b such that trials b..k still determine k to `se_max`: how old the
    # information behind the k shown is (None: the trials do not determine it at all)
    measured_trial: int | None = None
    # the memory's oldest trials disagree with the rest about k and no refit settles it
    disputed: bool = False
    check_trial: int | None = None  # the check trial this k was measured on (if one)
    se_max: float = 0.05  # ClinicalConfig.k_se_max: above it the k shown is uncertain

    @property
    def uncertain(self) -> bool | None:
        if self.se is None:
            return None
        return self.at_bound or self.disputed or not self.se <= self.se_max


@dataclass(frozen=True)
class ClinicalStep:
    """The estimator's conclusion after trial k (committed by `ClinicalState.commit`)."""

    residuals: np.ndarray  # r_i over the memory
    selection: Selection  # q(k) with hysteresis and dwell
    estimate: CandidateParams | None  # the refined model theta_k (None without refine)
    change: bool  # the change test fired on trial k: the memory restarted there
    memory: tuple[Trial, ...]
    level: float  # mean squared output error per sample of the segment's best joint fit
    report: KReport = KReport()
    checked: KReport | None = None  # k as the segment's last check trial measured it
    gain: float = 1.0  # the stimulation's effectiveness g (1: not fitted, the map as calibrated)
    delay: int = 0  # the model's input delay [samples] (step 3)
    stimulated: int = 0  # trials with stimulation so far
    scan_next: bool = False  # the next step tries every delay (after a change)
    # the fits of step 3 at the delays it tried, {d: theta} (the next step's warm starts)
    delay_fits: dict[int, np.ndarray] = field(default_factory=dict)
    # the trials each of those fits explains, {d: memory} (their costs bound the next fits')
    delay_fits_on: dict[int, tuple[Trial, ...]] = field(default_factory=dict)
    # (q, d, theta): where the joint fit's second opinion (from candidate q at delay d) ended
    second_opinion: tuple[int, int, np.ndarray] | None = None
    # step 10 in a drift (clinical.drift): the segment's first trial with its fit alone, and
    # the patient's drift per trial measured between the last two anchors (None: no drift)
    anchor: Anchor | None = None
    drift_rate: np.ndarray | None = None
    # step 10: the last k that was confident when measured (its standard error at the
    # measurement within k_se_max), the newest trial of its data and whether the change test
    # fired since (k_shown.consistent_k)
    confident: tuple[KReport, int, bool] | None = None


@dataclass(frozen=True)
class ClinicalEstimate:
    """What the clinical mode adds to a trial's update (`TrialUpdate.clinical`)."""

    # the refined model the controller uses (TrialUpdate.params is the bank's candidate
    # nearest to it in residual); None in clinical mode without the fit
    estimate: CandidateParams | None = None
    change_detected: bool = False  # a change of the patient was detected on this trial
    # the k shown to the therapist (from the trials that agree about it, KReport), its
    # standard error from the fit's Fisher information, whether it is uncertain (standard
    # error above k_se_max, or k on the fit's bound), and the newest trial whose data (with the
    # later ones) still determine it
    k_shown: float | None = None
    k_se: float | None = None
    k_uncertain: bool | None = None
    k_measured_trial: int | None = None
    # check trials (fesapp.control.clinical.checks): whether trial k was one and the fraction
    # of the learned input it applied; the same for the coming trial k+1
    was_check: bool = False
    assistance: float = 1.0
    next_check: bool = False
    next_assistance: float = 1.0
    # with fit_gain: the stimulation's effectiveness g the fit found (1: the stimulation map
    # as calibrated; below 1, e.g. fatigue: less movement per unit of input); None until a
    # trial with stimulation has measured it
    gain: float | None = None
    # the input delay between stimulation and muscle the model uses [s] (step 3)
    delay_s: float | None = None
