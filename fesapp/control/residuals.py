"""The residual bank (emmilc.md section 4, paper Theorems 1 and 2), all candidates at once.

For candidate i and trial b, `inc_i[b] = sqrt(e^T (I + G_i G_i^T)^-1 e)` with
`e = y_b - G_i (u_b + H_i r~)`. A deterministic Kalman filter (`Sigma(0) = 0`, unit measurement
noise, process noise B B^T) factorises `I + G G^T`, so its innovations nu give `inc^2 = sum nu^T
S^-1 nu` in O(N) per candidate.

Two structural facts make the whole bank cheap:
- the gains depend only on the dynamics (zeta, omega, k), never on data: one filter per distinct
  dynamics d, precomputed (the paper grid: 160 dynamics for 800 candidates);
- the filter is linear, and the voluntary input `H_i r~ = k_i B_{T_i} r~` is data-independent, so
  the innovation of candidate i is `a_d - k_i c_{d,T}` where `a_d` is the innovation of filter d
  run on the trial's data (y_b, u_b) and `c_{d,T}` its precomputed response to the reference of
  duration T. After whitening by `S^-1/2`, `inc_i^2 = |a|^2 - 2 k <a, c> + k^2 |c|^2`.
"""

from __future__ import annotations

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.plant import Plant, candidate_plant
from fesapp.control.recurrence import LinearRecurrence
from fesapp.control.reference import minimum_jerk

# Below this ratio of inc^2 to its expanded terms, recompute the innovation directly: the
# expansion loses relative accuracy when a candidate explains the data almost exactly.
_CANCELLATION_RATIO = 1e-6


def lifted_increment(G: np.ndarray, e: np.ndarray) -> float:
    """The definition: `sqrt(e^T (I + G G^T)^-1 e)` with the lifted G (tests, small N)."""
    e = np.ravel(e)
    return float(np.sqrt(e @ np.linalg.solve(np.eye(len(e)) + G @ G.T, e)))


def kalman_gains(plants: list[Plant], N: int) -> tuple[np.ndarray, np.ndarray]:
    """Per plant and sample: the gain `L = Sigma C^T S^-1` (D, N, n, o) and the whitening
    `W = chol(S)^-1` (D, N, o, o), `S = C Sigma C^T + I`, so that `|W nu|^2 = nu^T S^-1 nu`."""
    A = np.stack([p.A for p in plants])
    B = np.stack([p.B for p in plants])
    C = np.stack([p.C for p in plants])
    D, n, o = len(plants), A.shape[1], C.shape[1]
    Ct = C.transpose(0, 2, 1)
    BBt = B @ B.transpose(0, 2, 1)
    Sigma = np.zeros((D, n, n))
    L = np.empty((D, N, n, o))
    W = np.empty((D, N, o, o))
    eye_o = np.eye(o)
    if o == 1:
        # One output: S is a scalar, the solve a division and chol(S)^-1 = 1/sqrt(S) (the same
        # gains, without three LAPACK calls per sample).
        At = A.transpose(0, 2, 1)
        for t in range(N):
            SigCt = Sigma @ Ct
            S = C @ SigCt + 1.0
            L[:, t] = SigCt / S
            W[:, t] = 1.0 / np.sqrt(S)
            Sigma = Sigma - L[:, t] @ (C @ Sigma)
            Sigma = A @ Sigma @ At + BBt
            Sigma = 0.5 * (Sigma + Sigma.transpose(0, 2, 1))
        return L, W
    for t in range(N):
        S = C @ Sigma @ Ct + eye_o
        SigCt = Sigma @ Ct
        L[:, t] = np.linalg.solve(S, SigCt.transpose(0, 2, 1)).transpose(0, 2, 1)
        W[:, t] = np.linalg.inv(np.linalg.cholesky(S))
        Sigma = Sigma - L[:, t] @ C @ Sigma
        Sigma = A @ Sigma @ A.transpose(0, 2, 1) + BBt
        Sigma = 0.5 * (Sigma + Sigma.transpose(0, 2, 1))
    return L, W


def _contract(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """`M v` in block layout: M (b|1, p, q, ...) times v (b, q, ...) -> (b, p, ...) as q
    broadcast products; a missing leading axis of M means the same matrix at every sample."""
    if M.ndim == v.ndim:  # M (p, q, 1, D): constant over the samples
        M = M[None]
    out = M[:, :, 0] * v[:, None, 0]
    for j in range(1, v.shape[1]):
        out += M[:, :, j] * v[:, None, j]
    return out


class ResidualBank:
    """Precomputed filters for a candidate bank; `increments(u, y)` scores one trial.

    Dynamics are processed in chunks of `chunk` filters so that memory stays bounded for large
    banks (100,000 candidates)."""

    def __init__(
        self,
        bank: CandidateBank,
        N: int,
        Ts: float,
        kernel: np.ndarray,
        channels: int = 1,
        chunk: int = 512,
    ) -> None:
        self.bank, self.N, self.Ts, self.channels = bank, N, Ts, channels
        self.kernel = np.atleast_1d(np.asarray(kernel, dtype=float))
        plants = [candidate_plant(z, w, k, Ts, channels) for (z, w, k) in bank.dynamics]
        self.plants = plants
        D = len(plants)
        # Distinct (dynamics, duration) pairs and each candidate's pair.
        nT = len(bank.durations)
        pairs, self._pair_of = np.unique(bank.dyn_index * nT + bank.T_index, return_inverse=True)
        self._pair_dyn = pairs // nT
        pair_T = pairs % nT
        self._dyn_of = bank.dyn_index
        self._k = bank.k
        refs = np.stack([minimum_jerk(self.kernel, T, N) for T in bank.durations])  # (nT, N, m)
        o = plants[0].o
        self._c = np.empty((len(pairs), N, o))
        self._chunks: list[
            tuple[slice, LinearRecurrence, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
        ] = []
        for lo in range(0, D, chunk):
            sl = slice(lo, min(lo + chunk, D))
            part = plants[sl]
            A = np.stack([p.A for p in part])
            B = np.stack([p.B for p in part])
            C = np.stack([p.C for p in part])
            L, W = kalman_gains(part, N)
            AL = A[:, None] @ L  # xhat(t+1) = A (I - L C) xhat + A L y + B v
            filters = LinearRecurrence(A[:, None] - AL @ C[:, None])
            # The filter's coefficients in the recurrence's block layout (see innovations).
            self._chunks.append(
                (
                    sl,
                    filters,
                    filters.blocks(AL),  # (b, n, o, nb, D)
                    B.transpose(1, 2, 0)[:, :, None],  # (n, m, 1, D)
                    C.transpose(1, 2, 0)[:, :, None],  # (o, n, 1, D)
                    filters.blocks(W),  # (b, o, o, nb, D)
                )
            )
            # c_{d,T}: whitened innovation response of filter d to v = reference of duration T,
            # all of a chunk's pairs at once as extra right-hand sides (padded with zeros).
            sel = np.flatnonzero((self._pair_dyn >= sl.start) & (self._pair_dyn < sl.stop))
            local = self._pair_dyn[sel] - sl.start
            slot = np.zeros(len(sel), dtype=np.intp)
            counts = np.zeros(len(part), dtype=np.intp)
            for j, dl in enumerate(local):
                slot[j] = counts[dl]
                counts[dl] += 1
            v = np.zeros((len(part), max(int(counts.max()), 1), N, refs.shape[2]))
            v[local, slot] = refs[pair_T[sel]]
            X = filters.solve(np.einsum("dnm,drtm->dtnr", B, v))[:, :-1]
            c = np.einsum("dtij,djn,dtnr->drti", W, C, X)
            self._c[sel] = c[local, slot]
        self._cc = np.einsum("pto,pto->p", self._c, self._c)
        # Pairs are sorted by dynamics; in a full product grid each has all durations, so the
        # cross terms are one batched matrix product without gathering copies.
        self._full_grid = len(pairs) == D * nT

    def innovations(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whitened innovations `W (y - C xhat)` of every dynamics' filter run on (u, y) with
        no voluntary input: shape (D, N, o)."""
        N = self.N
        u = np.asarray(u, dtype=float).reshape(N, -1)
        y = np.asarray(y, dtype=float).reshape(N, -1)
        out = np.empty((len(self.plants), N, y.shape[1]))
        for sl, filters, AL, B, C, W in self._chunks:
            # In the recurrence's block layout (sample, component, block, dynamics) every step
            # below is a few products over contiguous rows of all dynamics, with no reordering
            # of the data between them (einsum and stacked 2x2 matmuls are several times slower).
            ys, us = filters.blocks(y[None]), filters.blocks(u[None])  # (b, o|m, nb, 1)
            g = _contract(AL, ys) + _contract(B, us)  # A L y + B u: (b, n, nb, D)
            X = filters.solve_blocks(g)[:-1]  # xhat(0..N-1)
            a = ys - _contract(C, X)
            out[sl] = filters.unblocks(_contract(W, a))
        return out

    def increments(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """`inc_i` for every candidate from the applied input u (N, m) and output y (N, o)."""
        a = self.innovations(u, y)
        aa = np.einsum("dto,dto->d", a, a)
        if self._full_grid:
            D, N, o = a.shape
            c = self._c.reshape(D, -1, N * o)
            ac = (c @ a.reshape(D, N * o, 1)).reshape(-1)
        else:
            ac = np.einsum("pto,pto->p", a[self._pair_dyn], self._c)
        k, p, d = self._k, self._pair_of, self._dyn_of
        inc2 = aa[d] - 2.0 * k * ac[p] + k * k * self._cc[p]
        scale = aa[d] + k * k * self._cc[p]
        risky = np.flatnonzero(inc2 < _CANCELLATION_RATIO * scale)
        if risky.size:
            nu = a[d[risky]] - k[risky, None, None] * self._c[p[risky]]
            inc2[risky] = np.einsum("ito,ito->i", nu, nu)
        return np.sqrt(np.maximum(inc2, 0.0))
