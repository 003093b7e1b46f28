"""Dwell from convergence (paper Theorem 3: `sup alpha(P_i, Psi(P_i), Delta - 1, 1) < 0.5`).

For each candidate with its own controller and an exact model, trial 1 is voluntary only, so
`e_1 = B_i r~ - G_i H_i r~ = (I - k_i G_i) b_i`, and NOILC contracts the error as
`e_{j+1} = (I + Q G G^T)^-1 e_j` (emmilc.md section 3). The dwell is the smallest `Delta >= 1` with
`||e_Delta|| < ||e_1|| / 2` for every candidate, i.e. after `Delta - 1` NOILC trials.

With `G G^T = U diag(lam) U^T` (one eigendecomposition per distinct dynamics, shared by every T),
`||e_(n+1)||^2 = sum_j c_j^2 (1 + Q lam_j)^(-2 n)` with `c = U^T e_1`: monotone in n, so each
candidate's count is found by bisection without forming any power of the matrix.
"""

from __future__ import annotations

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.plant import candidate_plant, lifted
from fesapp.control.reference import minimum_jerk

MAX_DWELL = 100_000


def _trials_to_halve(c2: np.ndarray, rho2: np.ndarray, limit: int) -> int | None:
    """Smallest n >= 0 with sum c2 rho2^n < sum c2 / 4; None if not within `limit`."""
    total = c2.sum()
    if total == 0.0:
        return 0

    def ok(n: int) -> bool:
        return float(np.sum(c2 * rho2**n)) < 0.25 * total

    if not ok(limit):
        return None
    lo, hi = -1, limit  # ok(hi) holds; ok(lo) is treated as false
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if mid >= 0 and ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def dwell_per_candidate(
    bank: CandidateBank,
    N: int,
    Ts: float,
    Q: float,
    kernel: float | np.ndarray,
    max_dwell: int = MAX_DWELL,
) -> np.ndarray:
    """The smallest dwell of each candidate, (M,) integers (each >= 1)."""
    if int(N) != N or N < 2:
        raise ValueError(f"N must be a whole number of samples >= 2, got {N!r}")
    if not (np.isfinite(Q) and Q > 0):
        raise ValueError(f"NOILC weight Q must be positive, got {Q!r}")
    r = np.atleast_1d(np.asarray(kernel, dtype=float))
    if r.ndim != 1 or not np.all(np.isfinite(r)):
        raise ValueError(f"kernel must be a number or a 1-D list of numbers, got {kernel!r}")
    out = np.empty(len(bank), dtype=int)
    for d, (z, w, k) in enumerate(bank.dynamics):
        G = lifted(candidate_plant(z, w, k, Ts, channels=len(r)), N)
        lam, U = np.linalg.eigh(G @ G.T)
        rho2 = (1.0 / (1.0 + Q * np.clip(lam, 0.0, None))) ** 2
        for i in np.flatnonzero(bank.dyn_index == d):
            b = minimum_jerk(r, int(bank[i].T), N).reshape(-1)  # time-major, as G
            e1 = b - k * (G @ b)
            n = _trials_to_halve((U.T @ e1) ** 2, rho2, max_dwell - 1)
            if n is None:
                raise ValueError(
                    f"candidate {bank[i].as_dict()} does not halve its error within "
                    f"{max_dwell} trials"
                )
            out[i] = max(n + 1, 1)
    return out


def auto_dwell(bank: CandidateBank, N: int, Ts: float, Q: float, kernel: float | np.ndarray) -> int:
    """The smallest dwell such that every candidate's nominal error after dwell - 1 NOILC trials
    is under half its initial (voluntary-only) value."""
    return int(dwell_per_candidate(bank, N, Ts, Q, kernel).max())
