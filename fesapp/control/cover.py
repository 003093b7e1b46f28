"""Cover radius of a candidate set over an uncertainty box (paper Section V, emmilc.md section 8).

The cover radius is `sup over plants P of the box of min over candidates i of d(P, P_i)`, with `d`
the candidate distance of `fesapp.control.candidate_gap`. It is estimated from below by a dense
scrambled Sobol sample plus the box corners, then refined by bounded Nelder-Mead searches started
from the worst samples. The nearest candidate search prunes with a coarse frequency grid (a lower
bound of the nu-gap on the full grid), so it is exact with respect to the full grid.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from fesapp.control.candidate_gap import (
    Features,
    MetricSetup,
    dynamics_distance,
    features,
    paired_dynamics_distance,
    voluntary_distance,
)
from fesapp.control.gap import gap_metric, nu_gap
from fesapp.control.plant import CandidateParams

AXES = ("zeta", "omega", "k", "T")
COARSE_STRIDE = 8  # every 8th frequency of the grid gives the pruning lower bound


@dataclass(frozen=True)
class Box:
    """Uncertainty box: closed interval per parameter, lo <= hi (a point when equal)."""

    lo: tuple[float, float, float, float]
    hi: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        for name, a, b in zip(AXES, self.lo, self.hi, strict=True):
            if not (np.isfinite(a) and np.isfinite(b)) or a > b:
                raise ValueError(f"{name} range must be finite with low <= high, got {a}:{b}")
        lo = dict(zip(AXES, self.lo, strict=True))
        if lo["zeta"] <= 0 or lo["omega"] <= 0 or lo["k"] < 0 or lo["T"] < 1:
            raise ValueError(
                f"box outside the plant family (zeta, omega > 0, k >= 0, T >= 1): {lo}"
            )

    @classmethod
    def from_ranges(cls, ranges: Mapping[str, tuple[float, float]]) -> Box:
        missing = [a for a in AXES if a not in ranges]
        if missing:
            raise ValueError(f"box lacks {', '.join(missing)}")
        return cls(
            tuple(float(ranges[a][0]) for a in AXES), tuple(float(ranges[a][1]) for a in AXES)
        )

    @classmethod
    def hull(cls, candidates: Sequence[CandidateParams]) -> Box:
        p = params_of(candidates)
        return cls(tuple(p.min(axis=0)), tuple(p.max(axis=0)))

    @property
    def span(self) -> np.ndarray:
        return np.asarray(self.hi) - np.asarray(self.lo)

    def scale(self, x: np.ndarray) -> np.ndarray:
        """Map points of the unit cube to the box."""
        return np.asarray(self.lo) + np.asarray(x) * self.span

    def corners(self) -> np.ndarray:
        return np.array(list(itertools.product(*zip(self.lo, self.hi, strict=True))))

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        """Scrambled Sobol points in the box (n rounded up to a power of two), on its faces of
        every dimension (n / 4^(4 - dim) points over all faces of a dimension) and the corners:
        cover radii are often attained on the boundary, where candidates lie on one side only."""
        m = max(int(np.ceil(np.log2(max(n, 2)))), 1)
        parts = [
            self.corners(),
            self.scale(qmc.Sobol(d=4, scramble=True, seed=seed).random_base2(m)),
        ]
        for dim in (3, 2, 1):
            faces = list(itertools.combinations(range(4), 4 - dim))
            per_face = max(int(n / 4 ** (4 - dim) / (len(faces) * 2 ** (4 - dim))), 2)
            sob = qmc.Sobol(d=4, scramble=True, seed=seed + 7919 * dim)
            x = sob.random_base2(max(int(np.ceil(np.log2(per_face))), 1))
            for fixed in faces:
                for ends in itertools.product((0.0, 1.0), repeat=len(fixed)):
                    y = x.copy()
                    y[:, list(fixed)] = ends
                    parts.append(self.scale(y))
        return np.unique(np.concatenate(parts), axis=0)

    def as_dict(self) -> dict[str, list[float]]:
        return {a: [lo, hi] for a, lo, hi in zip(AXES, self.lo, self.hi, strict=True)}


def params_of(candidates: Sequence[CandidateParams]) -> np.ndarray:
    return np.array([[c.zeta, c.omega, c.k, c.T] for c in candidates], dtype=float)


@dataclass
class CandidateIndex:
    """Precomputed features of a candidate set, grouped by distinct dynamics (T only enters v)."""

    params: np.ndarray
    setup: MetricSetup
    feats: Features = field(init=False)
    dyn_feats: Features = field(init=False)
    dyn_of: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.params = np.atleast_2d(np.asarray(self.params, dtype=float))
        if len(self.params) == 0:
            raise ValueError("the candidate set is empty")
        self.feats = features(self.params, self.setup)
        _, first, self.dyn_of = np.unique(
            self.params[:, :3], axis=0, return_index=True, return_inverse=True
        )
        self.dyn_of = self.dyn_of.ravel()
        self.dyn_feats = features(self.params[first], self.setup)

    def __len__(self) -> int:
        return len(self.params)


def nearest(
    pf: Features, index: CandidateIndex, prune: bool = True, keep: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each plant of `pf` to its nearest candidate, and that candidate's index.

    With `prune`, the nu-gap on every 8th frequency (a lower bound) ranks the candidates and the
    full grid is evaluated only until no remaining lower bound beats the best distance found."""
    Ts = index.setup.Ts
    vol = voluntary_distance(pf, index.feats)
    if not prune:
        d = np.maximum(dynamics_distance(pf, index.dyn_feats, Ts)[:, index.dyn_of], vol)
        j = np.argmin(d, axis=1)
        return d[np.arange(len(d)), j], j
    coarse = dynamics_distance(
        pf.freq_subset(COARSE_STRIDE), index.dyn_feats.freq_subset(COARSE_STRIDE), Ts
    )
    lower = np.maximum(coarse[:, index.dyn_of], vol)
    order = np.argsort(lower, axis=1)
    best = np.full(len(lower), np.inf)
    arg = np.zeros(len(lower), dtype=np.intp)
    todo = np.arange(len(lower))
    start, M = 0, lower.shape[1]
    while len(todo) and start < M:
        j = order[todo, start : start + keep]
        rows = np.broadcast_to(todo[:, None], j.shape)
        dyn = paired_dynamics_distance(pf, rows, index.dyn_feats, index.dyn_of[j], Ts)
        d = np.maximum(dyn, vol[rows, j])
        k = np.argmin(d, axis=1)
        dk = d[np.arange(len(d)), k]
        better = dk < best[todo]
        best[todo[better]] = dk[better]
        arg[todo[better]] = j[better, k[better]]
        start += keep
        if start < M:
            todo = todo[lower[todo, order[todo, start]] < best[todo]]
    return best, arg


@dataclass(frozen=True)
class CoverReport:
    radius: float  # on the frequency grid of MetricSetup
    radius_exact: float  # the worst plant's distance with the exact nu-gap
    worst_plant: tuple[float, float, float, float]
    nearest: CandidateParams
    nearest_index: int
    exact_gap: float  # gap metric of the dynamics, worst plant to its nearest candidate
    voluntary: float
    samples: int
    evaluations: int

    def as_dict(self) -> dict:
        return {
            "cover_radius": self.radius_exact,
            "cover_radius_grid": self.radius,
            "worst_plant": dict(zip(AXES, self.worst_plant, strict=True)),
            "nearest_candidate": self.nearest.as_dict(),
            "nearest_index": self.nearest_index,
            "at_worst": {
                "dynamics_gap_exact": self.exact_gap,
                "voluntary_gap": self.voluntary,
            },
            "samples": self.samples,
            "evaluations": self.evaluations,
        }


def cover_radius(
    candidates: Sequence[CandidateParams],
    box: Box,
    setup: MetricSetup | None = None,
    samples: int = 4096,
    starts: int = 4,
    maxfev: int = 120,
    seed: int = 0,
    index: CandidateIndex | None = None,
) -> CoverReport:
    """The cover radius of `candidates` over `box`, with the worst plant found."""
    setup = setup or MetricSetup()
    if samples < 1 or starts < 0:
        raise ValueError(f"samples must be >= 1 and starts >= 0, got {samples}, {starts}")
    index = index or CandidateIndex(params_of(candidates), setup)
    pts = box.sample(samples, seed)
    dist, _ = nearest(features(pts, setup), index)
    evals = len(pts)
    span = np.where(box.span > 0, box.span, 1.0)

    def objective(x: np.ndarray) -> float:
        p = np.clip(np.asarray(box.lo) + x * span, box.lo, box.hi)
        return -float(nearest(features(p[None, :], setup), index)[0][0])

    best_x, best_d = pts[np.argmax(dist)], float(dist.max())
    for i in np.argsort(dist)[::-1][:starts]:
        x0 = (pts[i] - np.asarray(box.lo)) / span
        res = minimize(
            objective,
            x0,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * 4,
            options={
                "maxfev": maxfev,
                "xatol": 1e-4,
                "fatol": 1e-6,
                "initial_simplex": _simplex(x0),
            },
        )
        evals += res.nfev
        if -res.fun > best_d:
            best_d = -res.fun
            best_x = np.clip(np.asarray(box.lo) + res.x * span, box.lo, box.hi)
    wf = features(best_x[None, :], setup)
    d, _ = nearest(wf, index)
    exact, j_exact, gap = _exact_nearest(wf, index, float(d[0]))
    f = features(np.array([best_x, index.params[j_exact]]), setup)
    return CoverReport(
        radius=float(d[0]),
        radius_exact=exact,
        worst_plant=tuple(float(x) for x in best_x),
        nearest=candidates[j_exact],
        nearest_index=j_exact,
        exact_gap=gap,
        voluntary=float(voluntary_distance(f, f)[0, 1]),
        samples=len(pts),
        evaluations=evals,
    )


def _exact_nearest(
    wf: Features, index: CandidateIndex, grid_min: float
) -> tuple[float, int, float]:
    """Exact d (nu-gap without frequency grid) from one plant to the candidates whose grid
    distance is within 0.01 of the grid minimum (the grid underestimates by far less), and the
    exact gap metric of the dynamics to the nearest of them."""
    full = np.maximum(
        dynamics_distance(wf, index.dyn_feats, index.setup.Ts)[0, index.dyn_of],
        voluntary_distance(wf, index.feats)[0],
    )
    close = np.flatnonzero(full <= grid_min + 0.01)
    vol = voluntary_distance(wf, index.feats)[0]
    dyn_exact = {}
    for dj in np.unique(index.dyn_of[close]):
        dyn_exact[dj] = nu_gap(tuple(wf.tf[0]), tuple(index.dyn_feats.tf[dj]), dt=index.setup.Ts)
    d = np.array([max(dyn_exact[index.dyn_of[c]], vol[c]) for c in close])
    # Ties (candidates differing only in T when the dynamics dominate): the closest voluntary map.
    best = int(close[np.lexsort((vol[close], np.round(d, 12)))[0]])
    dj = index.dyn_of[best]
    gap = gap_metric(tuple(wf.tf[0]), tuple(index.dyn_feats.tf[dj]), dt=index.setup.Ts)
    return float(np.min(d)), best, gap


def _simplex(x0: np.ndarray, step: float = 0.05) -> np.ndarray:
    """A small simplex inside the unit cube around x0."""
    pts = [x0]
    for i in range(len(x0)):
        x = x0.copy()
        x[i] = x[i] + step if x[i] + step <= 1.0 else x[i] - step
        pts.append(x)
    return np.clip(np.array(pts), 0.0, 1.0)
