"""Steps 3 and 9: the joint fit of the patient's parameters theta = (zeta, omega, k, T[, g]) to
the memory (least squares on the output error, fesapp.control.refine) and the refined model it
gives."""

from __future__ import annotations

import numpy as np

from fesapp.control.plant import CandidateParams
from fesapp.control.refine import Prior


def start_candidates(residuals: np.ndarray, q: int, dyn_index: np.ndarray, n: int) -> list[int]:
    """Step 3 (a fresh fit). The candidates a fit starts from: the selected q, then the bank's
    best by residual, one per distinct dynamics, `n` in all."""
    out: list[int] = []
    seen: set[int] = set()
    for i in [q, *np.argsort(residuals, kind="stable")[: 4 * n]]:
        d = int(dyn_index[i])
        if d in seen:
            continue
        seen.add(d)
        out.append(int(i))
        if len(seen) >= n:
            break
    return out


def gain_prior(level: float, noise_floor: float, gain: float, step_sd: float) -> Prior:
    """Step 3 with g fitted. The prior `g ~ N(g_{k-1}, (step_sd)^2)` as a residual in the
    output's units: weight = sigma / step_sd, sigma the segment's noise level (at least the
    noise floor)."""
    level = level if np.isfinite(level) else 0.0
    sigma = np.sqrt(max(level, noise_floor**2))
    return Prior(4, gain, sigma / step_sd)


def same_model(a: CandidateParams | None, b: CandidateParams, resolution: float) -> bool:
    """Step 9. Within the fit's resolution: `resolution` relative in zeta and omega, absolute
    in k, the same T."""
    if a is None:
        return False
    return (
        abs(a.zeta - b.zeta) <= resolution * a.zeta
        and abs(a.omega - b.omega) <= resolution * a.omega
        and abs(a.k - b.k) <= resolution
        and a.T == b.T
    )


def refined_model(
    params: np.ndarray,
    previous: CandidateParams | None,
    gain_previous: float,
    change: bool,
    resolution: float,
) -> tuple[CandidateParams, float]:
    """Step 9. The model theta_k the controller of trial k+1 is built on, and g: the fit's, or
    the previous ones where the fit did not move beyond its resolution (the controller and the
    k shown stay steady)."""
    z, w, kk, T = params[:4]
    estimate = CandidateParams(float(z), float(w), float(kk), int(T))
    gain = float(params[4]) if len(params) > 4 else gain_previous
    if not change and same_model(previous, estimate, resolution):
        estimate = previous
        if abs(gain - gain_previous) <= resolution * gain_previous:
            gain = gain_previous
    return estimate, gain
