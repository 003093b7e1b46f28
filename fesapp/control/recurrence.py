"""Batched linear recurrences `x(t+1) = F(t) x(t) + g(t)`, `x(0) = 0`, solved in one LAPACK call.

Kalman filters, observers and the NOILC costate all reduce to such recurrences with data-
independent `F`. Written as one block lower-bidiagonal system per batch member (unknowns ordered
batch, time, state), the whole batch is a single triangular banded solve (`dtbtrs`), which avoids
a Python loop over the N samples of a trial.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack


class LinearRecurrence:
    """Band storage precomputed for `F` (batch, N, n, n); `solve(g)` for each right-hand side."""

    def __init__(self, F: np.ndarray) -> None:
        F = np.asarray(F, dtype=float)
        if F.ndim != 4 or F.shape[2] != F.shape[3]:
            raise ValueError(f"F must have shape (batch, N, n, n), got {F.shape}")
        self.batch, self.N, self.n, _ = F.shape
        n, N = self.n, self.N
        kd = 2 * n - 1
        # Unknowns x(1..N) per batch member; row (b, t, i) holds x(t+1)_i - sum_j F(t)_ij x(t)_j.
        ab = np.zeros((kd + 1, self.batch * N * n))
        ab[0] = 1.0
        if N > 1:
            for i in range(n):
                for j in range(n):
                    # lower band storage: ab[row - col, col]; col = (b, t-1, j), row = (b, t, i)
                    band = ab[n + i - j].reshape(self.batch, N, n)
                    band[:, : N - 1, j] = -F[:, 1:, i, j]
        self._ab = np.asfortranarray(ab)

    def solve(self, g: np.ndarray) -> np.ndarray:
        """States x(0..N) for inputs g (batch, N, n) or several right-hand sides (batch, N, n, r).

        Returns shape (batch, N + 1, n[, r]) with x(0) = 0."""
        g = np.asarray(g, dtype=float)
        squeeze = g.ndim == 3
        if squeeze:
            g = g[..., None]
        if g.shape[:3] != (self.batch, self.N, self.n):
            raise ValueError(
                f"g must have shape {(self.batch, self.N, self.n)}[+ (r,)], got {g.shape}"
            )
        r = g.shape[3]
        rhs = np.asfortranarray(g.reshape(self.batch * self.N * self.n, r))
        x, info = lapack.dtbtrs(self._ab, rhs, uplo=b"L")
        if info != 0:  # unit diagonal: cannot be singular; a failure is a programming error
            raise RuntimeError(f"banded triangular solve failed (info={info})")
        out = np.zeros((self.batch, self.N + 1, self.n, r))
        out[:, 1:] = x.reshape(self.batch, self.N, self.n, r)
        return out[..., 0] if squeeze else out
