"""Step 10 in a drift: the k shown from the trials after the segment's anchor, with what the
anchor told about the patient carried over as a prior that widens with the patient's drift.

A slow drift (fatigue: every trial the patient's zeta, omega, k and T move a little) makes the
change test fire every few trials (a trial's drift is more than the noise), so the memory is
one or two trials from slightly different patients. The first trial after a restart (the
anchor) has an input designed for an earlier patient: it is informative, and its fit alone is
the patient of that trial. The next trials have a nearly converged input and from the model of
the anchor they differ only by the drift; their joint fit with the anchor assumes one patient
and, k being weakly determined against the dynamics by a near-converged input, trades k for the
dynamics to explain the drift (k 0.00 with T at its bound, or k 0.11-0.26 for a true 0.3-0.42
with a standard error of 0.005-0.025, on the simulated drift).

This is a Kalman update instead: the anchor's fit theta_a with its information A_a (Fisher,
`F_a / sigma^2`) is the prior of the patient after it, widened by the drift per trial measured
between the last two anchors (`drift_rate`): `theta ~ N(theta_a, A_a^-1 + (n rate)^2)`, n the
trials since the anchor (a random walk would be `n rate^2`; a drift is a trend, so its offset
grows with n). The newest trial alone is fitted with that prior, and the standard error of k is
the posterior's, `((F / sigma^2 + Pi)^-1)_kk`: it holds the drift the newest trial does not
resolve. The trials between the anchor and the newest are left out: fitted with the newest as
one patient they are the same mistake again (on `delay_40_drift`, trials 26-27 after the anchor
25 wanted k 0 with an error of 0.013: the two patients' difference, 0.03 rad^2, is some 1200
noise variances). Only the k shown: the controller keeps the joint fit of the memory.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Anchor(NamedTuple):
    """The first trial of a segment (after a change or a cut to one trial): its number, the
    fit of it alone, and that fit's information matrix `F / sigma^2` (p x p)."""

    trial: int
    params: np.ndarray
    information: np.ndarray


def drift_rate(
    previous: Anchor | None, anchor: Anchor, gap_max: int, floor: np.ndarray
) -> np.ndarray | None:
    """The patient's drift per trial [units of theta] measured between two anchors, where they
    are at most `gap_max` trials apart (a drift: the change test fired on consecutive short
    segments), each entry at least `floor`; None otherwise (a single change: the patient before
    it says nothing about the one after it)."""
    if previous is None or len(previous.params) != len(anchor.params):
        return None
    gap = anchor.trial - previous.trial
    if not 0 < gap <= gap_max:
        return None
    return np.maximum(np.abs(anchor.params - previous.params) / gap, floor)


def drift_prior(anchor: Anchor, rate: np.ndarray, trials_since: int) -> np.ndarray:
    """The information matrix of the prior `N(theta_a, A_a^-1 + D)`, `D = diag(n rate)^2`, n =
    `trials_since` the anchor, by Woodbury (`A_a` may be singular: a trial that does not
    determine every parameter): `D^-1 - D^-1 (A_a + D^-1)^-1 D^-1`."""
    d_inv = 1.0 / (max(int(trials_since), 1) * np.asarray(rate, dtype=float)) ** 2
    A = np.asarray(anchor.information, dtype=float)
    inner = A + np.diag(d_inv)
    out = np.diag(d_inv) - d_inv[:, None] * np.linalg.solve(inner, np.diag(d_inv))
    return 0.5 * (out + out.T)


def prior_root(information: np.ndarray, sigma: float) -> np.ndarray:
    """R with `R^T R = sigma^2 Pi`: the prior as residuals `R (x - theta_a)` in the output's
    units [rad], beside the output error of the trials (whose squares are rad^2)."""
    w, V = np.linalg.eigh(0.5 * (information + information.T))
    return (np.sqrt(np.maximum(w, 0.0)) * float(sigma))[:, None] * V.T


def posterior_k_se(F: np.ndarray, sigma2: float, prior: np.ndarray) -> float:
    """The standard error of k (entry 2) of the posterior: `((F / sigma^2 + Pi)^-1)_kk`, F the
    Gauss-Newton information `J^T J` of the fitted trials; inf where it is singular."""
    H = np.asarray(F, dtype=float) / float(sigma2) + prior
    d = np.sqrt(np.maximum(np.diag(H), 0.0))
    if not np.all(d > 0) or not np.all(np.isfinite(H)):
        return float("inf")
    Hs = H / np.outer(d, d)
    if np.linalg.cond(Hs) > 1e12:
        return float("inf")
    var = np.linalg.inv(Hs)[2, 2] / d[2] ** 2
    return float(np.sqrt(var)) if var > 0 else float("inf")
