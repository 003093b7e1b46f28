"""Gap metric and nu-gap (Vinnicombe) of SISO LTI plants, through normalised coprime factors.

A plant is given as a transfer function `(num, den)` (coefficients, highest power first) or a
state space `(A, B, C, D)`; `dt=None` means continuous time, a number means discrete time.

Method (exact up to polynomial root finding, no frequency grid):
- Discrete plants are mapped to continuous time by the bilinear map `z = (1 + s) / (1 - s)`. It
  maps the unit circle onto the imaginary axis and the disc onto the open left half-plane, so it
  preserves H-infinity norms, winding numbers and therefore both metrics.
- Normalised right coprime factors: with `P = n / d` coprime, `q` the Hurwitz spectral factor of
  `d d~ + n n~` (`p~(s) = p(-s)`), the graph symbol `G = [n; d] / q` is inner.
- Chordal distance `|S(jw)| = |P1 - P2| / sqrt((1+|P1|^2)(1+|P2|^2))`, with
  `S = (n2 d1 - d2 n1) / (q1 q2)`; its supremum is found at the stationary points of a rational
  function of `w^2`.
- nu-gap: `sup |S|` if `det(G2~ G1)` has winding number 0 on the imaginary axis, else 1.
- Directed gap (Georgiou): `inf_{Q in H_inf} ||G1 - G2 Q||`. Rotating by the unitary
  `[G2~; G2_perp]` gives `inf_Q ||[R - Q; S]||` with `R = G2~ G1`; it is at most gamma iff
  `||S|| <= gamma` and the Hankel norm of `R W^-1` is at most 1, where `W` is the spectral factor
  of `gamma^2 - S~ S` (Georgiou and Smith). Bisection over gamma. The gap is the larger of the
  two directed gaps.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.linalg import solve_continuous_lyapunov
from scipy.signal import ss2tf

__all__ = ["chordal_distance", "directed_gap", "gap_metric", "gapmetric", "nu_gap"]

PlantSpec = Sequence  # (num, den) or (A, B, C, D)

_ROOT_TOL = 1e-9  # relative tolerance for cancelling common roots and for axis roots


# ---- polynomials (numpy highest-first coefficient arrays) ----


def _trim(p: np.ndarray) -> np.ndarray:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    scale = np.max(np.abs(p)) if p.size else 0.0
    if scale == 0.0:
        return np.zeros(1)
    nz = np.flatnonzero(np.abs(p) > 1e-14 * scale)
    return p[nz[0] :]


def _deg(p: np.ndarray) -> int:
    return len(p) - 1 if np.any(p) else -1


def _mirror(p: np.ndarray) -> np.ndarray:
    """Coefficients of p(-s)."""
    n = len(p) - 1
    return p * (-1.0) ** (n - np.arange(len(p)))


def _even_part_in_x(e: np.ndarray) -> np.ndarray:
    """For an even polynomial e(s) = psi(s^2), the coefficients of psi(-x): e(jw) at x = w^2."""
    n = len(e) - 1
    if n % 2:
        e = np.concatenate([[0.0], e])
        n += 1
    psi = e[::2]  # coefficients of s^n, s^(n-2), ..., s^0 -> powers x^(n/2) ... x^0
    powers = np.arange(n // 2, -1, -1)
    return psi * (-1.0) ** powers


def _hurwitz_factor(e: np.ndarray) -> np.ndarray | None:
    """Hurwitz p with p(s) p(-s) = e(s) for an even e positive on the imaginary axis; None if e
    has a root on (or too near) the axis."""
    e = _trim(e)
    n = len(e) - 1
    if n % 2:
        raise ValueError("spectral factorisation needs an even polynomial")
    m = n // 2
    lead = e[0] * (-1.0) ** m
    if lead <= 0:
        return None
    if m == 0:
        return np.array([np.sqrt(lead)])
    ys = np.roots(e[::2])  # roots in y = s^2
    s_roots = -np.sqrt(ys.astype(complex))  # principal sqrt has Re >= 0
    scale = np.maximum(1.0, np.abs(s_roots))
    if np.any(s_roots.real > -_ROOT_TOL * scale):
        return None
    return np.sqrt(lead) * np.real(np.poly(s_roots))


def _cancel_common(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remove common roots (pole-zero cancellations), so that the factors are coprime."""
    if _deg(num) < 1 or _deg(den) < 1:
        return num, den
    zn, zd = list(np.roots(num)), list(np.roots(den))
    kept_n = []
    for z in zn:
        dist = [abs(z - p) for p in zd]
        j = int(np.argmin(dist)) if dist else -1
        if j >= 0 and dist[j] <= 1e-7 * max(1.0, abs(z)):
            zd.pop(j)
        else:
            kept_n.append(z)
    if len(kept_n) == len(zn):
        return num, den
    return num[0] * np.real(np.poly(kept_n)), den[0] * np.real(np.poly(zd))


# ---- plant input ----


def _as_tf(plant: PlantSpec) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(plant, np.ndarray) or not isinstance(plant, Sequence):
        raise TypeError("a plant is (num, den) or (A, B, C, D)")
    if len(plant) == 2:
        num, den = (np.atleast_1d(np.asarray(x, dtype=float)) for x in plant)
        if num.ndim != 1 or den.ndim != 1:
            raise ValueError("num and den of a SISO plant must be 1-D coefficient lists")
    elif len(plant) == 4:
        A, B, C, D = (np.atleast_2d(np.asarray(x, dtype=float)) for x in plant)
        if B.shape[1] != 1 or C.shape[0] != 1:
            raise ValueError(f"only SISO plants are supported, got B {B.shape}, C {C.shape}")
        if A.size == 0:
            num, den = D.ravel()[:1], np.ones(1)
        else:
            num, den = ss2tf(A, B, C, D)
            num = np.atleast_1d(num[0])
    else:
        raise ValueError(f"a plant is (num, den) or (A, B, C, D), got {len(plant)} items")
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ValueError("plant coefficients must be finite")
    den = _trim(den)
    if not np.any(den):
        raise ValueError("the denominator of a plant must not be zero")
    return _trim(num), den


def _bilinear(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Substitute z = (1 + s) / (1 - s) and clear the common (1 - s)^m denominator."""
    m = max(_deg(num), _deg(den), 0)

    def conv(p: np.ndarray) -> np.ndarray:
        out = np.zeros(m + 1)
        deg = _deg(p)
        for i, c in enumerate(p):
            j = deg - i  # power of z
            term = c * np.polymul(_binom_poly([1.0, 1.0], j), _binom_poly([-1.0, 1.0], m - j))
            out[m + 1 - len(term) :] += term
        return out

    return _trim(conv(num)), _trim(conv(den))


def _binom_poly(p: list[float], k: int) -> np.ndarray:
    out = np.ones(1)
    for _ in range(k):
        out = np.polymul(out, p)
    return out


class _Graph:
    """Normalised right coprime factors [n; d] / q of one continuous-time SISO plant."""

    def __init__(self, plant: PlantSpec, dt: float | None) -> None:
        num, den = _as_tf(plant)
        if dt is not None:
            if not (np.isfinite(dt) and dt > 0):
                raise ValueError(f"dt must be None (continuous) or a positive period, got {dt!r}")
            num, den = _bilinear(num, den)
        num, den = _cancel_common(num, den)
        scale = max(np.max(np.abs(num)), np.max(np.abs(den)))
        self.n, self.d = num / scale, den / scale
        q = _hurwitz_factor(
            np.polyadd(np.polymul(self.d, _mirror(self.d)), np.polymul(self.n, _mirror(self.n)))
        )
        if q is None:
            raise ValueError("the plant's numerator and denominator share an imaginary-axis root")
        self.q = q
        self.m = _deg(q)


def _sup_ratio_x(a: np.ndarray, b: np.ndarray) -> float:
    """sup over x >= 0 of a(x) / b(x), with b > 0 on x >= 0 (both polynomials in x)."""
    a, b = _trim(a), _trim(b)
    cands = [0.0]
    stat = _trim(np.polysub(np.polymul(np.polyder(a), b), np.polymul(a, np.polyder(b))))
    if _deg(stat) >= 1:
        r = np.roots(stat)
        cands += [x.real for x in r if abs(x.imag) <= 1e-8 * max(1.0, abs(x)) and x.real > 0]
    vals = [np.polyval(a, x) / np.polyval(b, x) for x in cands]
    da, db = _deg(a), _deg(b)
    if da == db:
        vals.append(a[0] / b[0])
    elif da > db:
        return np.inf
    return float(max(vals))


def _chordal_sup(g1: _Graph, g2: _Graph) -> float:
    s = np.polysub(np.polymul(g2.n, g1.d), np.polymul(g2.d, g1.n))
    num = _even_part_in_x(np.polymul(s, _mirror(s)))
    q12 = np.polymul(g1.q, g2.q)
    den = _even_part_in_x(np.polymul(q12, _mirror(q12)))
    return float(np.sqrt(np.clip(_sup_ratio_x(num, den), 0.0, 1.0)))


def _winding_ok(g1: _Graph, g2: _Graph) -> bool:
    """wno det(G2~ G1) = 0: det(G2~ G1) = r / (q2~ q1), r = n2~ n1 + d2~ d1."""
    r = _trim(np.polyadd(np.polymul(_mirror(g2.n), g1.n), np.polymul(_mirror(g2.d), g1.d)))
    if _deg(r) != g1.m + g2.m:  # det vanishes at infinity
        return False
    if _deg(r) == 0:
        return True
    roots = np.roots(r)
    return int(np.sum(roots.real > 0)) == g2.m


def _hankel_norm_antistable(g1: _Graph, g2: _Graph, p: np.ndarray) -> float:
    """Hankel norm of the antistable part of r q2 / (q2~ p), the symbol R W^-1 of the test."""
    r = np.polyadd(np.polymul(_mirror(g2.n), g1.n), np.polymul(_mirror(g2.d), g1.d))
    X = np.polymul(r, g2.q)
    q2m = _mirror(g2.q)
    m2, M = g2.m, _deg(p)
    if m2 == 0:
        return 0.0
    size = m2 + M + 1
    # Unknowns: c (constant), Y (deg < m2), Z (deg < M): X = c q2~ p + Y p + Z q2~.
    cols = [np.polymul(q2m, p)]
    cols += [np.polymul(np.eye(1, m2, i)[0], p) for i in range(m2)]
    cols += [np.polymul(np.eye(1, M, i)[0], q2m) for i in range(M)] if M else []
    mat = np.zeros((size, size))
    for j, col in enumerate(cols):
        col = np.asarray(col, dtype=float)
        mat[size - len(col) :, j] = col
    rhs = np.zeros(size)
    rhs[size - len(X) :] = X[-size:] if len(X) > size else X
    sol = np.linalg.solve(mat, rhs)
    Y = sol[1 : 1 + m2]
    # The antistable part Y / q2~ has the Hankel norm of its stable mirror Y(-s) / q2(s).
    qm = g2.q / g2.q[0]
    Ys = _mirror(Y) / g2.q[0]
    # Controllable canonical realisation of Ys / qm.
    A = np.zeros((m2, m2))
    A[0, :] = -qm[1:]
    if m2 > 1:
        A[1:, :-1] = np.eye(m2 - 1)
    B = np.zeros((m2, 1))
    B[0, 0] = 1.0
    C = Ys.reshape(1, m2)
    P = solve_continuous_lyapunov(A, -B @ B.T)
    Qg = solve_continuous_lyapunov(A.T, -C.T @ C)
    ev = np.linalg.eigvals(P @ Qg)
    return float(np.sqrt(max(np.max(ev.real), 0.0)))


def _directed(g1: _Graph, g2: _Graph, tol: float) -> float:
    lo = _chordal_sup(g1, g2)
    if lo >= 1.0 - 1e-12:
        return 1.0
    s = np.polysub(np.polymul(g2.n, g1.d), np.polymul(g2.d, g1.n))
    ss = np.polymul(s, _mirror(s))
    q12 = np.polymul(g1.q, g2.q)
    qq = np.polymul(q12, _mirror(q12))

    def feasible(gamma: float) -> bool:
        p = _hurwitz_factor(np.polysub(gamma * gamma * qq, ss))
        return p is not None and _hankel_norm_antistable(g1, g2, p) <= 1.0

    hi = 1.0
    if not feasible(hi - 1e-12):
        return 1.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _graphs(p1: PlantSpec, p2: PlantSpec, dt: float | None) -> tuple[_Graph, _Graph]:
    return _Graph(p1, dt), _Graph(p2, dt)


def chordal_distance(p1: PlantSpec, p2: PlantSpec, dt: float | None = None) -> float:
    """sup over frequency of the chordal distance `|P1 - P2| / sqrt((1+|P1|^2)(1+|P2|^2))`."""
    return _chordal_sup(*_graphs(p1, p2, dt))


def nu_gap(p1: PlantSpec, p2: PlantSpec, dt: float | None = None) -> float:
    """Vinnicombe's nu-gap: the chordal supremum if the winding number condition holds, else 1."""
    g1, g2 = _graphs(p1, p2, dt)
    if not _winding_ok(g1, g2):
        return 1.0
    return _chordal_sup(g1, g2)


def directed_gap(p1: PlantSpec, p2: PlantSpec, dt: float | None = None, tol: float = 1e-9) -> float:
    """Directed gap `inf_{Q in H_inf} ||G1 - G2 Q||_inf` of normalised graph symbols."""
    return _directed(*_graphs(p1, p2, dt), tol)


def gap_metric(p1: PlantSpec, p2: PlantSpec, dt: float | None = None, tol: float = 1e-9) -> float:
    """The gap metric: the larger of the two directed gaps."""
    g1, g2 = _graphs(p1, p2, dt)
    return max(_directed(g1, g2, tol), _directed(g2, g1, tol))


def gapmetric(p1: PlantSpec, p2: PlantSpec, dt: float | None = None) -> tuple[float, float]:
    """`(gap, nugap)` like MATLAB's `gapmetric`."""
    g1, g2 = _graphs(p1, p2, dt)
    gap = max(_directed(g1, g2, 1e-9), _directed(g2, g1, 1e-9))
    nug = _chordal_sup(g1, g2) if _winding_ok(g1, g2) else 1.0
    return gap, nug
