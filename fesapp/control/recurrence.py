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
        n = self.n
        self.b = b = max(1, math.isqrt(self.N))
        self.nb = -(-self.N // b)
        W = self.nb * self.batch
        # F(jb + i) of batch member d at [i, :, :, (j, d)]; past N the identity (x then stays).
        Fs = self.blocks(F, pad=np.eye(n)).reshape(b, n, n, W)
        self._F = Fs[..., None]  # (b, n, n, W, 1)
        # Psi[i] = F(jb+i-1) ... F(jb) of every block, i = 0..b, built column by column as
        # right-hand sides (b+1, n, W, n), then stored as matrices (b+1, n, n, W, 1).
        Psi = np.empty((b + 1, n, W, n))
        Psi[0] = np.eye(n)[:, None, :]
        for i in range(b):
            Psi[i + 1] = _apply(self._F[i], Psi[i])
        self._Psi = np.ascontiguousarray(Psi.transpose(0, 1, 3, 2))[..., None]

    def blocks(self, a: np.ndarray, pad: float | np.ndarray = 0.0) -> np.ndarray:
        """A per-sample array (batch, N, *k) in the block layout (b, *k, nb, batch), contiguous:
        sample jb + i of member d at [i, ..., j, d]; samples past N are `pad`. An array
        (1, N, *k) shared by all members gives (b, *k, nb, 1), which broadcasts."""
        a = np.asarray(a, dtype=float)
        batch, N, k = a.shape[0], a.shape[1], a.shape[2:]
        if N != self.N or batch not in (1, self.batch):
            raise ValueError(f"expected shape ({self.batch}, {self.N}, ...), got {a.shape}")
        ap = np.empty((batch, self.nb * self.b, *k))
        ap[:, :N] = a
        ap[:, N:] = pad
        ap = ap.reshape(batch, self.nb, self.b, *k)
        order = (2, *range(3, 3 + len(k)), 1, 0)
        return np.ascontiguousarray(ap.transpose(order))

    def unblocks(self, a: np.ndarray) -> np.ndarray:
        """The inverse of `blocks`: (b, *k, nb, batch) to (batch, N, *k)."""
        k = a.ndim - 3
        order = (a.ndim - 1, a.ndim - 2, 0, *range(1, 1 + k))
        out = a.transpose(order).reshape(a.shape[-1], self.nb * self.b, *a.shape[1 : 1 + k])
        return out[:, : self.N]

    def solve_blocks(self, gs: np.ndarray) -> np.ndarray:
        """States x(jb + i), i = 0..b, for inputs g in the block layout (b, n, nb, batch[, r]):
        shape (b + 1, n, nb, batch[, r]); x(jb + b) is the next block's start."""
        b, n, nb, batch = self.b, self.n, self.nb, self.batch
        squeeze = gs.ndim == 4
        g = gs.reshape(b, n, nb * batch, -1)
        # Zero-start response of every block, z[i] for i = 0..b (z[0] = 0).
        z = np.empty((b + 1, *g.shape[1:]))
        z[0] = 0.0
        z[1] = g[0]
        for i in range(1, b):
            _apply(self._F[i], z[i], out=z[i + 1])
            z[i + 1] += g[i]
        # Block starts: x(0) = 0, x((j+1) b) = z_j(b) + Psi_j(b) x(jb). The first block's
        # transitions include F(0), which must not act on x(0) = 0: s_0 = 0 makes it so.
        s = np.empty(g.shape[1:])
        s[:, :batch] = 0.0
        for j in range(nb - 1):
            cur, nxt = slice(j * batch, (j + 1) * batch), slice((j + 1) * batch, (j + 2) * batch)
            s[:, nxt] = z[b][:, cur] + _apply(self._Psi[b][:, :, cur], s[:, cur])
        x = _apply(self._Psi, s)
        x += z
        return x.reshape(b + 1, n, nb, batch) if squeeze else x.reshape(b + 1, n, nb, batch, -1)

    def solve(self, g: np.ndarray) -> np.ndarray:
        """States x(0..N) for inputs g (batch, N, n) or several right-hand sides (batch, N, n, r).

        Returns shape (batch, N + 1, n[, r]) with x(0) = 0."""
        g = np.asarray(g, dtype=float)
        if g.ndim not in (3, 4) or g.shape[:3] != (self.batch, self.N, self.n):
            raise ValueError(
                f"g must have shape {(self.batch, self.N, self.n)}[+ (r,)], got {g.shape}"
            )
        gs = self.blocks(g)  # (b, n, [r,] nb, batch)
        if g.ndim == 4:
            gs = np.ascontiguousarray(np.moveaxis(gs, 2, -1))  # (b, n, nb, batch, r)
        x = self.solve_blocks(gs)[1:]  # x(jb + i + 1)
        if g.ndim == 4:
            x = np.moveaxis(x, -1, 2)
        out = np.empty((self.batch, self.N + 1, *g.shape[2:]))
        out[:, 0] = 0.0
        out[:, 1:] = self.unblocks(x)
        return out


_REDUCE_MAX = 256  # W r up to this: one product and one sum (numpy's call overhead dominates)


def _apply(M: np.ndarray, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """`M v` for M (..., n, n, W, 1) and v (..., n, W, r): n broadcast multiply-adds over the
    contiguous W axis (into `out` if given). For a short W (one trial's NOILC and observer
    recurrences: W = blocks, ~20) the n products are one broadcast product and the n - 1
    additions one sum over that axis, which numpy adds in the same order, j = 0..n-1: the same
    numbers (test_recurrence) in 2 calls instead of 2n - 1."""
    n = M.shape[-3]
    if v.shape[-2] * v.shape[-1] <= _REDUCE_MAX:
        return np.add.reduce(M * v[..., None, :, :, :], axis=-3, out=out)
    out = np.multiply(M[..., :, 0, :, :], v[..., None, 0, :, :], out=out)
    for j in range(1, n):
        out += M[..., :, j, :, :] * v[..., None, j, :, :]
    return out
