"""Batched linear recurrences `x(t+1) = F(t) x(t) + g(t)`, `x(0) = 0`, in numpy alone.

Kalman filters, observers and the NOILC costate all reduce to such recurrences with data-
independent `F`. A Python loop over the N samples of a trial costs N numpy calls per solve; the
trial is instead cut into about sqrt(N) blocks of b samples, and with the block transitions
`Psi_j(i) = F(jb+i-1) ... F(jb)` precomputed (they depend on F only), a solve is
- the zero-start response `z_j` of every block at once (b steps, vectorised over blocks),
- the block starts `s_{j+1} = z_j(b) + Psi_j(b) s_j` (one step per block),
- `x(jb + i) = z_j(i) + Psi_j(i) s_j` (one vectorised product),
so about 2 sqrt(N) numpy steps instead of N, and no LAPACK routine numpy does not have (scipy's
banded solver costs a third of a second to import; `fesapp simulate` would pay it every run).
The result equals the sequential recursion to round-off (tested against the loop).
"""

from __future__ import annotations

import math

import numpy as np


class LinearRecurrence:
    """Block transitions precomputed for `F` (batch, N, n, n); `solve(g)` for each right-hand
    side. `F(0)` never acts (x(0) = 0).

    Arrays are laid out state-first, `(step, n, [n,] W[, r])` with `W = (block, batch)`
    flattened, so that every numpy operation runs over one contiguous vector of all blocks and
    batch members (a stack of 2x2 products, one call each, is 10x slower)."""

    def __init__(self, F: np.ndarray) -> None:
        F = np.asarray(F, dtype=float)
        if F.ndim != 4 or F.shape[2] != F.shape[3]:
            raise ValueError(f"F must have shape (batch, N, n, n), got {F.shape}")
        self.batch, self.N, self.n, _ = F.shape
        N, n, batch = self.N, self.n, self.batch
        self.b = b = max(1, math.isqrt(N))
        self.nb = nb = -(-N // b)
        # F in blocks, padded with the identity past N (x then stays): Fs[i, :, :, (j, d)] is
        # F(jb + i) of batch member d.
        Fp = np.empty((batch, nb * b, n, n))
        Fp[:, :N] = F
        Fp[:, N:] = np.eye(n)
        Fs = Fp.reshape(batch, nb, b, n, n).transpose(2, 3, 4, 1, 0).reshape(b, n, n, nb * batch)
        self._F = np.ascontiguousarray(Fs)[..., None]  # (b, n, n, W, 1)
        # Psi[i] = F(jb+i-1) ... F(jb) of every block, i = 0..b.
        # Built column by column as right-hand sides (b+1, n, W, n), then stored as matrices.
        Psi = np.empty((b + 1, n, nb * batch, n))
        Psi[0] = np.eye(n)[:, None, :]
        for i in range(b):
            Psi[i + 1] = _apply(self._F[i], Psi[i])
        self._Psi = np.ascontiguousarray(Psi.transpose(0, 1, 3, 2))[..., None]  # (b+1, n, n, W, 1)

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
        batch, N, n, r = g.shape
        b, nb = self.b, self.nb
        W = nb * batch
        gp = np.zeros((batch, nb * b, n, r))
        gp[:, :N] = g
        gs = gp.reshape(batch, nb, b, n, r).transpose(2, 3, 1, 0, 4).reshape(b, n, W, r)
        # Zero-start response of every block, z[i] for i = 0..b (z[0] = 0).
        z = np.empty((b + 1, n, W, r))
        z[0] = 0.0
        z[1] = gs[0]
        for i in range(1, b):
            z[i + 1] = _apply(self._F[i], z[i])
            z[i + 1] += gs[i]
        # Block starts: x(0) = 0, x((j+1) b) = z_j(b) + Psi_j(b) x(jb). The first block's
        # transitions include F(0), which must not act on x(0) = 0: s_0 = 0 makes it so.
        s = np.empty((n, W, r))
        s[:, :batch] = 0.0
        for j in range(nb - 1):
            cur, nxt = slice(j * batch, (j + 1) * batch), slice((j + 1) * batch, (j + 2) * batch)
            s[:, nxt] = z[b][:, cur] + _apply(self._Psi[b][:, :, cur], s[:, cur])
        x = z[1:] + _apply(self._Psi[1:], s)  # (b, n, W, r)
        out = np.empty((batch, N + 1, n, r))
        out[:, 0] = 0.0
        xs = x.reshape(b, n, nb, batch, r).transpose(3, 2, 0, 1, 4).reshape(batch, nb * b, n, r)
        out[:, 1:] = xs[:, :N]
        return out[..., 0] if squeeze else out


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """`M v` for M (..., n, n, W, 1) and v (..., n, W, r): n broadcast multiply-adds over the
    contiguous W axis."""
    n = M.shape[-3]
    out = M[..., :, 0, :, :] * v[..., None, 0, :, :]
    for j in range(1, n):
        out += M[..., :, j, :, :] * v[..., None, j, :, :]
    return out
