"""Step 10: the k shown to the therapist, from the trials that agree about it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from fesapp.control.clinical.estimate import KReport
from fesapp.control.refine import TrialWindow, k_standard_errors, k_without_first


def stale_start(
    x: np.ndarray,
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    k_bounds: tuple[float, float],
    stale_z: float,
    stale_k: float,
    k_se_max: float,
    hac_lag: int = 0,
) -> tuple[int, np.ndarray | None, float]:
    """Step 10. Where the oldest trials of the memory carry k's information but disagree with
    the rest about it (a drift: they are from the patient of some trials ago), the segment
    restarts after them. Returns (trials to drop, the start for the refit, the standard error
    of k from the rest) or (0, None, inf). Only where the remaining trials determine k
    themselves, so the informative first trials after a step are never dropped for converged
    ones (which cannot contradict them). `hac_lag` (a rig, whose mismatch with the model is
    not white: `ClinicalConfig.drift_guard`): the standard errors are the k shown's
    (Newey-West, `k_report`). The white-noise ones understate what trials with pulsed, delayed
    stimulation determine, and the cut then dropped the informative first trial after a change
    for converged ones that only seemed to determine k (the mock rig: k 0.09-0.26 for 0.3). In
    simulation the white-noise errors hold, and there the larger ones kept stale trials of a
    drift (delay_40_drift: k within 0.1 on 60 % of trials 16-40 instead of 76 %)."""
    shift, se = k_without_first(x, window, kernel, Ts, noise_floor, hac_lag=hac_lag)
    ratio = np.abs(shift) / se
    ok = (ratio > stale_z) & (np.abs(shift) > stale_k) & (se <= k_se_max)
    if not ok.any():
        return 0, None, np.inf
    j = int(np.argmax(np.where(ok, ratio, -1.0)))
    x0 = x.copy()
    x0[2] = np.clip(x0[2] + shift[j], k_bounds[0], k_bounds[1])
    return j, x0, float(se[j])


def k_report(
    x: np.ndarray,
    window: TrialWindow,
    trials: Sequence[int],
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    k_bounds: tuple[float, float],
    k_se_max: float,
    resolution: float,
    disputed: bool,
    hac_lag: int = 0,
) -> KReport:
    """Step 10. The fitted k of x with its standard error (Fisher information of the window),
    whether it lies on the fit's bound, and the newest of `trials` (the window's trial numbers)
    from which on the trials still determine k to `k_se_max`. With `hac_lag` the standard
    error also holds for residuals correlated along the trial (refine.k_standard_errors)."""
    kk = float(x[2])
    se = k_standard_errors(x, window, kernel, Ts, noise_floor, hac_lag=hac_lag)
    ok = np.flatnonzero(se <= k_se_max)
    lo, hi = k_bounds
    return KReport(
        k=kk,
        se=float(se[0]),
        at_bound=bool(min(kk - lo, hi - kk) <= resolution * (hi - lo)),
        measured_trial=int(trials[ok[-1]]) if ok.size else None,
        disputed=disputed,
        se_max=k_se_max,
    )


def measured(report: KReport) -> KReport:
    """The report as it was at its measurement (its standard error before `aged`)."""
    if report.se_measured is None:
        return report
    return replace(report, se=report.se_measured, se_measured=None)


def aged(report: KReport, k: int, walk: float) -> KReport:
    """Step 10, the age of a measurement. Between measurements the patient's k may move
    (fatigue, attention, a change the converged learning cannot see: the plant's k acts on the
    tracking error only). The model is a random walk, `k_{b+1} = k_b + w_b` with `w_b ~ N(0,
    walk^2)` per trial, so a k measured on trial m with standard error s is, after trial k, known
    to `sqrt(s^2 + (k - m) walk^2)`: the Kalman filter's time update. The standard error at the
    measurement is kept (`se_measured`), so that aging again starts from it. A report with no
    measured trial (the trials do not determine k to `se_max`) is left as it is: its error is
    already above the limit and its data are those of the newest trials."""
    if report.se is None or report.measured_trial is None or not walk > 0:
        return report
    base = report.se if report.se_measured is None else report.se_measured
    n = max(int(k) - int(report.measured_trial), 0)
    return replace(report, se=float(np.sqrt(base**2 + n * walk**2)), se_measured=float(base))


def consistent_k(
    confident: KReport | None, new: KReport, k: int, walk: float, jump: float = 0.0
) -> KReport | None:
    """Step 10, a vague k does not replace a good one. Where the new k is uncertain by its
    standard error (not on the fit's bound, not disputed: those errors mean nothing) and agrees
    with the last confident k within 2 of its own standard errors, the k shown is the estimate
    of k given both: their precision-weighted mean (a Kalman measurement update of the
    confident k, aged to trial k, by the new one), with the posterior's standard error
    `(1/s_c^2 + 1/s_n^2)^(-1/2)`, measured on trial k where that is within `se_max` (else
    uncertain, as the rules say). None where the rule does not apply (no confident k, the new
    k is certain, or it contradicts the old: then it replaces it). The caller passes a
    confident k whose data are not the new one's (else the two are one measurement), and
    `jump` where the change test fired since it: a detected change may have moved k by more
    than the walk, so the confident k's variance gets `jump^2` on top of its age."""
    if confident is None or confident.k is None or new.k is None or new.se is None:
        return None
    if not new.uncertain or new.at_bound or new.disputed or not new.se > 0:
        return None
    old = aged(confident, k, walk)
    if not (old.se is not None and 0 < old.se < np.inf):
        return None
    old = replace(old, se=float(np.hypot(old.se, jump)))
    if abs(new.k - old.k) > 2.0 * new.se:
        return None
    w_old = 1.0 / old.se**2
    w_new = 1.0 / new.se**2 if np.isfinite(new.se) else 0.0
    kk = float((w_old * old.k + w_new * new.k) / (w_old + w_new))
    se = float(1.0 / np.sqrt(w_old + w_new))
    return KReport(
        k=kk,
        se=se,
        se_measured=se,
        measured_trial=k if se <= new.se_max else None,
        se_max=new.se_max,
    )
