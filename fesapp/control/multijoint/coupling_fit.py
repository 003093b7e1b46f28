"""The coupling calibration: the arm's gravity coupling between joints, from the stimulation
ramps of a multi-joint session (issue 25; docs/control.md "Several joints").

During joint j's ramp the patient is relaxed and only channel j stimulates, slowly (tens of
us per second, the movement takes seconds): the other joints move only because the arm couples
them. Quasi-static (theta'' and theta' negligible against the stiffness, the ramp being slow
against every joint's omega), each relaxed joint l of the arm model (arm.py) holds

    (1 + k_l) theta_l + sum_{m != l} gamma_lm theta_m = 0,

a linear relation between the measured angles: `theta_l = sum_m c_lm theta_m`, with
`c_lm = -gamma_lm / (1 + k_l)`. The ramp is not quite static (the relaxed joint lags, the
ramped one accelerates), so the whole row of the arm model is fitted, divided by
`omega_l^2 (1 + k_l)`:

    theta_l = -a_l theta_l' - b_l theta_l'' + sum_m c_lm theta_m + sum_m e_lm theta_m'',

linear in (a, b, c, e) given the angles and their derivatives (low-passed at SMOOTH_HZ, zero
phase; central differences). Only c is used; a, b and e take up the dynamics (without them c
came out 5-20 % low on the reach3 mock arm, with them within 5 %; e, the inertia coupling, is
too weakly determined by a slow ramp to be used). Each row l is one least squares over the
samples of every ramp in which joint l was relaxed; with o = 3 the two ramps that leave l
relaxed move its two regressors in turn, which is what separates them.

The patient's k_l is not known at the ramps: the decoupling uses `gamma_lm = -c_lm (1 + k_l)`
with the k_l of joint l's current model (`CouplingCalibration.coupling`). The inertia coupling
mu (theta'' terms) is not observable on a slow ramp and is left at zero: on the reach3 mock arm
the gravity coupling alone decouples the k's (docs/control.md: each joint's k within 0.01 of
the truth, against 0.17-0.26 off without a coupling model), the inertia coupling is left to
the learning as a repeating disturbance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fesapp.control.multijoint.arm import Coupling
from fesapp.control.qfilter import lowpass

SMOOTH_HZ = 4.0  # the angles' low-pass before they are differentiated (a ramp: < 1 Hz)
REST_SAMPLES = 20  # each ramp's rest: the mean of its first samples (before the pulses start)
MIN_SPAN_RAD = 0.05  # a regressor that moved less than this says nothing of its coupling


class CouplingFitError(ValueError):
    """The ramps do not determine the coupling (a joint that did not move, too few samples)."""


@dataclass(frozen=True)
class CouplingCalibration:
    """The ramps' coupling: `c` (o x o, zero diagonal) with `theta_l = sum_m c_lm theta_m` at
    rest, its standard errors, and how many samples each row was fitted on."""

    c: np.ndarray
    se: np.ndarray
    samples: tuple[int, ...]

    @property
    def joints(self) -> int:
        return int(self.c.shape[0])

    def gravity(self, k: Sequence[float]) -> np.ndarray:
        """`gamma_lm = -c_lm (1 + k_l)`, with each joint's current k."""
        kk = np.asarray(k, dtype=float).reshape(-1)
        if kk.shape != (self.joints,):
            raise ValueError(f"one k per joint: {self.joints}, got {kk.shape[0]}")
        g = -self.c * (1.0 + kk)[:, None]
        return np.clip(g, -1.0, 1.0)  # arm.Coupling's range (a larger one is not a coupling)

    def coupling(self, k: Sequence[float]) -> Coupling:
        """The decoupling's model: the gravity coupling at the joints' k, no inertia coupling
        (not observable on a slow ramp)."""
        return Coupling(np.zeros_like(self.c), self.gravity(k))

    def as_dict(self) -> dict[str, object]:
        return {
            "theta_per_theta": self.c.round(5).tolist(),
            "se": self.se.round(5).tolist(),
            "samples": list(self.samples),
        }


def coupling_from_ramps(ramps: Mapping[int, np.ndarray], Ts: float) -> CouplingCalibration:
    """The coupling of `ramps` {j: angles (n, o) [rad] during joint j's ramp, sampled every Ts
    [s], NaN where a sample was missed}: one ramp per joint, each from rest (module docstring).
    CouplingFitError where they do not determine it: a ramp missing, or a regressor that did
    not move."""
    if not ramps:
        raise CouplingFitError("no ramp to calibrate the coupling from")
    o = next(iter(ramps.values())).shape[1]
    missing = sorted(set(range(o)) - set(ramps))
    if missing:
        raise CouplingFitError(f"no ramp of joint(s) {missing}: every joint's ramp is needed")
    moved = {j: _kinematics(np.asarray(a, dtype=float), o, Ts) for j, a in ramps.items()}
    c = np.zeros((o, o))
    se = np.zeros((o, o))
    samples = []
    for row in range(o):
        others = [m for m in range(o) if m != row]
        parts = [moved[j] for j in range(o) if j != row]
        th, d1, d2 = (np.vstack([p[i] for p in parts]) for i in range(3))
        # the regressors: the others' angles (c), then the nuisance dynamics (a, b, e)
        X = np.column_stack([th[:, others], d1[:, row], d2[:, row], d2[:, others]])
        y = th[:, row]
        span = np.ptp(th[:, others], axis=0) if len(y) else np.zeros(len(others))
        if len(y) <= X.shape[1] or np.any(span < MIN_SPAN_RAD):
            raise CouplingFitError(
                f"joint {row}'s coupling: the other joints did not move enough during the ramps "
                f"(span {np.round(span, 3).tolist()} rad, at least {MIN_SPAN_RAD} needed)"
            )
        beta, *_ = np.linalg.lstsq(X, y, rcond=None)
        r = y - X @ beta
        dof = max(len(y) - X.shape[1], 1)
        cov = float(r @ r) / dof * np.linalg.pinv(X.T @ X)
        n = len(others)
        c[row, others] = beta[:n]
        se[row, others] = np.sqrt(np.maximum(np.diag(cov)[:n], 0.0))
        samples.append(len(y))
    return CouplingCalibration(c, se, tuple(samples))


def _kinematics(angles: np.ndarray, o: int, Ts: float) -> tuple[np.ndarray, ...]:
    """A ramp's angles from its rest (its first samples), low-passed, and their first and
    second derivatives; a missed sample (NaN) interpolated from its neighbours first."""
    if angles.ndim != 2 or angles.shape[1] != o or len(angles) < 3 * REST_SAMPLES:
        raise CouplingFitError(
            f"a ramp's angles must be (samples, {o}) with at least {3 * REST_SAMPLES} samples, "
            f"got {angles.shape}"
        )
    t = np.arange(len(angles))
    filled = np.empty_like(angles)
    for j in range(o):
        ok = np.isfinite(angles[:, j])
        if ok.sum() < len(angles) // 2:
            raise CouplingFitError("a ramp with most of its angle samples missing")
        filled[:, j] = np.interp(t, t[ok], angles[ok, j])
    rest = filled[:REST_SAMPLES].mean(axis=0)
    th = lowpass(filled - rest, SMOOTH_HZ, Ts)
    d1 = np.gradient(th, Ts, axis=0)
    return th, d1, np.gradient(d1, Ts, axis=0)
