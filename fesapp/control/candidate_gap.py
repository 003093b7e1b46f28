"""Distance between two candidates of the bank: dynamics `G` and voluntary map `G H` together.

## Definition

A candidate `P = (zeta, omega, k, T)` is the augmented plant of the paper (eq. 4),
`(u, r~) -> y = G u + G H r~`: FES input `u` in `l2[0, N)`, motion kernel `r~` (one number per
channel, here one), output `y` in `l2[0, N)`. It has two blocks:

- the dynamics `G` (ZOH discretisation at `Ts`), an LTI map `u -> y`;
- the voluntary map `r~ -> v r~`, `v = G H 1 = k G b_T` (`b_T` the unit minimum-jerk reference of
  duration T, so T only enters here): a rank-one map `R -> R^N` whose graph is the line spanned by
  `(1, v)` in `R x R^N` (kernel in rad, output in rad per sample, Euclidean norm over the trial).

The candidate distance is

    d(P1, P2) = max(nu_gap(G1, G2), sin angle((1, v1), (1, v2)))

- `nu_gap(G1, G2)` is Vinnicombe's nu-gap of the discrete plants (`fesapp.control.gap`); the paper
  states the lifted and unlifted gaps are equal, so the LTI value stands for the lifted `G`.
  nu-gap <= gap; on this plant family they agreed to 1e-6 in every pair computed (the check
  reports the exact gap at the worst plant).
- `sin angle` is the gap between the graphs of the two voluntary maps (the gap of two lines).

Both are metrics (gaps between graph subspaces), so `d` is a metric on augmented plants
`(G, G H)`; `d = 0` iff both blocks are equal. Relation to the gap of the whole lifted augmented
graph `S = {(u, r, G u + v r)}`: with `Gamma = {(u, 0, G u)}`, `E = span(0, 1, v)`, any
`x = g + e in S1` has `dist(x, S2) <= dist(g, Gamma2) + dist(e, E2)` and
`|g| + |e| <= sqrt(2 / (1 - c1)) |x|`, `c1 = cos angle(Gamma1, E1)`, hence

    delta(S1, S2) <= sqrt(2 / (1 - max(c1, c2))) * max(delta_N(G1, G2), delta_V)

with `delta_N` the gap of the finite-horizon lifted `G` (tests check the bound). Observed, not
proved: `delta_N <= gap(G1, G2)` of the LTI plants, approaching it as N grows (e.g. 0.3317 vs
0.3371 at N = 400), so `delta(S1, S2) <~ kappa d` with `kappa = sqrt(2 / (1 - max c))`, 1.66 to
2.17 at the corners of the paper grid (N = 400). `lifted_augmented_gap` computes the left side
exactly (principal angles, O(N^3)) for tests and spot checks; `d` costs
O(frequencies + N) per pair after precomputation, which is what the cover search needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import subspace_angles
from scipy.signal import lfilter

from fesapp.control.gap import nu_gap
from fesapp.control.plant import candidate_plant, lifted
from fesapp.control.reference import minimum_jerk

__all__ = [
    "Features",
    "MetricSetup",
    "candidate_distance",
    "distance_matrix",
    "dynamics_distance",
    "features",
    "lifted_augmented_gap",
    "paired_dynamics_distance",
    "voluntary_distance",
]


@dataclass(frozen=True)
class MetricSetup:
    """Trial length N [samples], sample period Ts [s] and the frequency grid of the nu-gap."""

    N: int = 400
    Ts: float = 0.01
    n_freq: int = 256
    w_min: float = 0.05  # rad/s; the grid also holds 0 and the Nyquist frequency

    def __post_init__(self) -> None:
        if int(self.N) != self.N or self.N < 2:
            raise ValueError(f"N must be a whole number of samples >= 2, got {self.N!r}")
        if not (np.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"Ts must be a positive period [s], got {self.Ts!r}")
        if self.n_freq < 8:
            raise ValueError(f"n_freq must be >= 8, got {self.n_freq!r}")

    @property
    def theta(self) -> np.ndarray:
        """Grid of normalised frequencies [rad/sample] in [0, pi]."""
        nyq = np.pi / self.Ts
        w = np.concatenate([[0.0], np.geomspace(min(self.w_min, nyq / 10), nyq, self.n_freq - 1)])
        return w * self.Ts


def zoh_batch(params: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH `A` (P, 2, 2) and `B` (P, 2) of G for rows (zeta, omega, k, ...) of `params`.

    Closed form for 2 x 2: `exp(M) = e^(t/2) (cosh(s) I + sinh(s)/s (M - t/2 I))`,
    `s^2 = (t/2)^2 - det M`, and `B_d = A_c^-1 (A_d - I) B_c` (`A_c` is invertible here)."""
    z, w, k = params[:, 0], params[:, 1], params[:, 2]
    w2 = w * w
    a21, a22 = -w2 * (1.0 + k), -2.0 * z * w
    Mc = np.zeros((len(params), 2, 2))
    Mc[:, 0, 1] = 1.0
    Mc[:, 1, 0] = a21
    Mc[:, 1, 1] = a22
    half = 0.5 * a22 * Ts
    s = np.sqrt(complex(1) * (half * half + a21 * Ts * Ts))  # det(M Ts) = -a21 Ts^2
    small = np.abs(s) < 1e-6
    s_safe = np.where(small, 1.0, s)
    shs = np.where(small, 1.0 + s * s / 6.0, np.sinh(s_safe) / s_safe).real
    ch = np.cosh(s).real
    eye = np.eye(2)[None]
    Ad = np.exp(half)[:, None, None] * (
        ch[:, None, None] * eye + shs[:, None, None] * (Mc * Ts - half[:, None, None] * eye)
    )
    # A_c^-1 = [[a22, -1], [-a21, 0]] / (-a21); B_c = [0, w^2].
    rhs = (Ad - eye)[:, :, 1] * w2[:, None]  # (A_d - I) B_c
    Bd = np.stack([(a22 * rhs[:, 0] - rhs[:, 1]) / (-a21), rhs[:, 0]], axis=1)
    return Ad, Bd


@dataclass(frozen=True)
class Features:
    """Per-plant data the distance needs: `unit` (3, P, F) the unit graph vector
    `(1, G) / sqrt(1 + |G|^2)` of G on the frequency grid as (c, Re G c, Im G c), `line` (P, N+1)
    the unit vector along (1, v), `tf` (P, 2, 3) the discrete (num, den) of G."""

    params: np.ndarray
    unit: np.ndarray
    line: np.ndarray
    tf: np.ndarray

    def take(self, idx: np.ndarray) -> Features:
        return Features(self.params[idx], self.unit[:, idx], self.line[idx], self.tf[idx])

    def freq_subset(self, stride: int) -> Features:
        return Features(self.params, self.unit[:, :, ::stride], self.line, self.tf)


def features(params: np.ndarray, setup: MetricSetup) -> Features:
    """Features of plants given as rows (zeta, omega, k, T); T may be fractional here."""
    params = np.atleast_2d(np.asarray(params, dtype=float))
    if params.shape[1] != 4:
        raise ValueError(f"params must have rows (zeta, omega, k, T), got shape {params.shape}")
    bad = ~np.all(np.isfinite(params), axis=1) | np.any(params[:, :2] <= 0, axis=1)
    bad |= (params[:, 2] < 0) | (params[:, 3] < 1)
    if np.any(bad):
        raise ValueError(f"invalid plant parameters: {params[bad][0].tolist()}")
    A, B = zoh_batch(params, setup.Ts)
    # G(z) = C adj(zI - A) B / det(zI - A) with C = [1, 0].
    num = np.stack([np.zeros(len(A)), B[:, 0], A[:, 0, 1] * B[:, 1] - A[:, 1, 1] * B[:, 0]], 1)
    tr = A[:, 0, 0] + A[:, 1, 1]
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    den = np.stack([np.ones(len(A)), -tr, det], 1)
    zz = np.exp(1j * setup.theta)
    zp = np.stack([zz * zz, zz, np.ones_like(zz)])  # powers for highest-first coefficients
    resp = (num @ zp) / (den @ zp)
    c = 1.0 / np.sqrt(1.0 + resp.real**2 + resp.imag**2)
    unit = np.stack([c, resp.real * c, resp.imag * c])
    # Voluntary output v = G (k b_T) for a unit kernel, all plants at once.
    N = setup.N
    t = np.arange(N)
    s = np.clip(t[None, :] / params[:, 3:4], 0.0, 1.0)
    u = params[:, 2:3] * s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    if len(A) <= 64:  # lfilter per plant is cheaper than a Python loop over the trial
        v = np.stack([lfilter(num[i], den[i], u[i]) for i in range(len(A))])
    else:
        v = np.empty((len(A), N))
        x = np.zeros((len(A), 2))
        for i in range(N):
            v[:, i] = x[:, 0]
            x = np.einsum("pij,pj->pi", A, x) + B * u[:, i : i + 1]
    line = np.concatenate([np.ones((len(A), 1)), v], axis=1)
    line /= np.linalg.norm(line, axis=1, keepdims=True)
    return Features(params=params, unit=unit, line=line, tf=np.stack([num, den], 1))


def _exact_nu(fa: Features, i: int, fb: Features, j: int, Ts: float) -> float:
    return nu_gap(tuple(fa.tf[i]), tuple(fb.tf[j]), dt=Ts)


def _chordal2_and_re(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Over the last (frequency) axis: max chordal^2 = 1 - min |<ga, gb>|^2 and min Re <ga, gb>
    (it has the sign of Re(1 + conj(Gb) Ga)), for broadcast unit vectors a, b (3, ..., F)."""
    re = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    im = a[1] * b[2] - a[2] * b[1]
    return 1.0 - (re * re + im * im).min(axis=-1), re.min(axis=-1)


def dynamics_distance(fa: Features, fb: Features, Ts: float) -> np.ndarray:
    """nu-gap of every G of `fa` to every G of `fb` on the frequency grid, (Pa, Pb).

    The winding number condition holds where `Re(1 + conj(G2) G1) > 0` on the whole grid; the rare
    pairs where it is not evident are computed exactly with `fesapp.control.gap.nu_gap`."""
    Pa, Pb, F = fa.unit.shape[1], fb.unit.shape[1], fa.unit.shape[2]
    chunk = max(1, 2_000_000 // max(1, Pb * F))  # bound the temporaries to ~16 MB each
    out = np.empty((Pa, Pb))
    for lo in range(0, Pa, chunk):
        c2, re = _chordal2_and_re(fa.unit[:, lo : lo + chunk, None, :], fb.unit[:, None, :, :])
        out[lo : lo + chunk] = np.sqrt(np.clip(c2, 0.0, 1.0))
        for i, j in zip(*np.nonzero(re <= 0), strict=True):
            out[lo + i, j] = _exact_nu(fa, lo + i, fb, j, Ts)
    return out


def paired_dynamics_distance(
    fa: Features, ia: np.ndarray, fb: Features, ib: np.ndarray, Ts: float
) -> np.ndarray:
    """nu-gap of the pairs (fa[ia[...]], fb[ib[...]]) on the frequency grid; shape of `ia`."""
    ia, ib = np.asarray(ia), np.asarray(ib)
    out = np.empty(ia.shape)
    flat_a, flat_b, flat_o = ia.ravel(), ib.ravel(), out.reshape(-1)
    chunk = max(1, 2_000_000 // fa.unit.shape[2])
    for lo in range(0, len(flat_a), chunk):
        a, b = flat_a[lo : lo + chunk], flat_b[lo : lo + chunk]
        c2, re = _chordal2_and_re(fa.unit[:, a], fb.unit[:, b])
        flat_o[lo : lo + chunk] = np.sqrt(np.clip(c2, 0.0, 1.0))
        for k in np.flatnonzero(re <= 0):
            flat_o[lo + k] = _exact_nu(fa, int(a[k]), fb, int(b[k]), Ts)
    return out


def voluntary_distance(fa: Features, fb: Features) -> np.ndarray:
    """Gap between the graphs of the voluntary maps: sin of the angle between the lines."""
    c = np.clip(np.abs(fa.line @ fb.line.T), 0.0, 1.0)
    return np.sqrt(1.0 - c * c)


def distance_matrix(fa: Features, fb: Features, setup: MetricSetup) -> np.ndarray:
    """Candidate distance d of every plant of `fa` to every plant of `fb`, (Pa, Pb)."""
    return np.maximum(dynamics_distance(fa, fb, setup.Ts), voluntary_distance(fa, fb))


def candidate_distance(p1: np.ndarray, p2: np.ndarray, setup: MetricSetup) -> float:
    """d between two plants (zeta, omega, k, T), with the nu-gap computed exactly."""
    f = features(np.array([p1, p2], dtype=float), setup)
    dyn = nu_gap(tuple(f.tf[0]), tuple(f.tf[1]), dt=setup.Ts)
    return float(max(dyn, voluntary_distance(f, f)[0, 1]))


def lifted_augmented_gap(p1: np.ndarray, p2: np.ndarray, N: int, Ts: float) -> float:
    """Exact gap between the graphs of the lifted augmented maps `[G, v]` (O(N^3); small N)."""
    bases = []
    for p in (p1, p2):
        z, w, k, T = (float(x) for x in p)
        G = lifted(candidate_plant(z, w, k, Ts), N)
        v = G @ (k * minimum_jerk(1.0, T, N)[:, 0])
        op = np.concatenate([G, v[:, None]], axis=1)
        bases.append(np.concatenate([np.eye(N + 1), op], axis=0))
    return float(np.sin(np.max(subspace_angles(bases[0], bases[1]))))
