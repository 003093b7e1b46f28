"""Steps 4-6: the change test, the late-change and drift cuts of the memory, the noise level."""

from __future__ import annotations

import numpy as np

from fesapp.control.refine import (
    TrialWindow,
    change_point_scores_of,
    k_standard_errors_of,
    predict,
    sensitivity,
)


def trial_errors(x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float) -> np.ndarray:
    """Steps 4-6. Each trial's mean squared output error per sample under the model x."""
    r = window.y - predict(x, window, kernel, Ts)
    return np.einsum("btc,btc->b", r, r) / (window.y.shape[1] * window.y.shape[2])


def unexplained_trials(
    errors: np.ndarray, change_ratio: float, level: float, noise_floor: float
) -> np.ndarray:
    """Step 4. The trials the joint fit cannot explain: mean squared error above `change_ratio`
    times the segment's noise level (floored at `noise_floor`^2). The newest one unexplained:
    the patient changed (a generalised likelihood ratio in spirit)."""
    return errors > change_ratio * max(level, noise_floor**2)


def drift_split(
    x: np.ndarray,
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    drift_score: float,
    keep: int,
    guard: bool,
    k_se_max: float,
    hac_lag: int = 0,
) -> int:
    """Step 5. Where the memory holds a slow drift (each trial only a little off the joint fit,
    so the change test does not fire, but together they pull the fit towards the patient of
    some trials ago): the split j at which refitting trials j..last alone would lower their
    error by more than `drift_score` noise variances (refine.change_point_scores), else 0.
    At least `keep` trials stay. With `guard` (a rig) they must also determine k themselves
    (standard error within k_se_max): the score test assumes white noise, and a rig's
    mismatch with the model is not (it repeats from trial to trial), so converged trials can
    score high; a cut there leaves trials that every k explains (y = B r~) and the refit
    wanders (on the mock rig: k 0.04 and T 4 s for a patient of 0.5 and 3.2 s, and a 10-degree
    error on the next trial). In simulation the premise holds, and there the cuts that help
    most leave trials with a standard error of k of 0.1-0.5. The guard's standard error is
    the k shown's (`hac_lag`, Newey-West): with the white-noise one, the converged trials after
    a change on the pulsed, delayed mock rig "determined" k to 0.047 and the cut removed the
    first trial after the change, the one that separates k from the dynamics (k 0.10 for 0.3)."""
    s = sensitivity(x, window, kernel, Ts, noise_floor, hac_lag=hac_lag if guard else 0)
    scores = change_point_scores_of(s)
    scores[len(scores) - keep + 1 :] = 0.0
    if guard:  # the same sensitivity: the same fit and window
        scores[~(k_standard_errors_of(s) <= k_se_max)] = 0.0
    j = int(np.argmax(scores))
    return j if scores[j] > drift_score else 0
