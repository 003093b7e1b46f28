"""Step 10: the k shown to the therapist, from the trials that agree about it."""

from __future__ import annotations

from collections.abc import Sequence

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
