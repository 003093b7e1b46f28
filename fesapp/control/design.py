"""Candidate set design: cover an uncertainty box within a radius with few candidates.

- `design_cover`: greedy set cover over a dense sample of the box. The pool of possible centres
  and the targets to cover are the same Sobol sample (T rounded to whole samples for the pool);
  the greedy step takes the centre covering the most uncovered targets. The result is verified
  with `cover_radius` (fresh sample plus local search); plants of the verification that are not
  covered join the targets and the design radius shrinks 2 %, until the check passes.
- `smallest_uniform`: the uniform (cell-centred, per-axis counts) grid with the fewest points whose
  checked cover radius is within the same radius: equal counts first, then per-axis decrements.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fesapp.control.candidate_gap import (
    MetricSetup,
    dynamics_distance,
    features,
    paired_dynamics_distance,
    voluntary_distance,
)
from fesapp.control.cover import (
    COARSE_STRIDE,
    Box,
    CandidateIndex,
    CoverReport,
    cover_radius,
    nearest,
    params_of,
)
from fesapp.control.plant import CandidateParams


def to_candidates(params: np.ndarray) -> list[CandidateParams]:
    return [CandidateParams(float(z), float(w), float(k), round(T)) for z, w, k, T in params]


def cover_matrix(pool: np.ndarray, targets: np.ndarray, radius: float, setup: MetricSetup):
    """Boolean (pool, targets): d(pool i, target j) <= radius. Coarse lower bounds first."""
    fp, ft = features(pool, setup), features(targets, setup)
    coarse = [f.freq_subset(COARSE_STRIDE) for f in (fp, ft)]
    lower = np.maximum(dynamics_distance(*coarse, setup.Ts), voluntary_distance(fp, ft))
    i, j = np.nonzero(lower <= radius)
    out = np.zeros(lower.shape, dtype=bool)
    # The cover only steers the greedy step (the check verifies it), so every 2nd frequency does.
    fp, ft = fp.freq_subset(2), ft.freq_subset(2)
    d = paired_dynamics_distance(fp, i, ft, j, setup.Ts)
    out[i[d <= radius], j[d <= radius]] = True
    return out


def greedy_cover(cover: np.ndarray) -> list[int]:
    """Greedy set cover: indices of pool rows covering every target column."""
    uncovered = np.ones(cover.shape[1], dtype=bool)
    if not np.all(cover.any(axis=0)):
        raise ValueError("some target is covered by no centre (is the pool the targets?)")
    chosen: list[int] = []
    gains = cover.sum(axis=1)
    while uncovered.any():
        i = int(np.argmax(gains))
        chosen.append(i)
        newly = cover[i] & uncovered
        uncovered &= ~cover[i]
        gains -= cover[:, newly].sum(axis=1)
    return chosen


@dataclass(frozen=True)
class DesignResult:
    candidates: list[CandidateParams]
    radius: float  # requested
    design_radius: float  # radius the final greedy cover used
    check: CoverReport
    rounds: int

    def as_dict(self) -> dict:
        return {
            "count": len(self.candidates),
            "radius": self.radius,
            "design_radius": self.design_radius,
            "rounds": self.rounds,
            "check": self.check.as_dict(),
        }


def _pool_of(targets: np.ndarray, box: Box) -> np.ndarray:
    pool = targets.copy()
    lo, hi = int(np.ceil(box.lo[3])), int(np.floor(box.hi[3]))
    pool[:, 3] = np.clip(np.round(pool[:, 3]), lo, hi) if lo <= hi else np.round(pool[:, 3])
    return pool


def design_cover(
    box: Box,
    radius: float,
    setup: MetricSetup | None = None,
    samples: int = 2048,
    check_samples: int = 4096,
    starts: int = 8,
    max_rounds: int = 6,
    seed: int = 0,
    verbose: bool = False,
) -> DesignResult:
    """A candidate list covering `box` within `radius`, verified by `cover_radius`."""
    if not 0 < radius < 1:
        raise ValueError(f"radius must lie in (0, 1), got {radius!r}")
    setup = setup or MetricSetup()
    targets = box.sample(samples, seed)
    r = radius
    for rounds in range(1, max_rounds + 1):
        pool = _pool_of(targets, box)
        chosen = greedy_cover(cover_matrix(pool, targets, r, setup))
        cands = to_candidates(pool[chosen])
        index = CandidateIndex(params_of(cands), setup)
        report = cover_radius(
            cands, box, setup, samples=check_samples, starts=starts, seed=seed + rounds, index=index
        )
        if verbose:
            print(f"round {rounds}: {len(cands)} at r={r:.4f}, check {report.radius_exact:.4f}")
        if report.radius_exact <= radius:
            return DesignResult(cands, radius, r, report, rounds)
        check_pts = box.sample(check_samples, seed + rounds)
        d, _ = nearest(features(check_pts, setup), index)
        missed = check_pts[d > r]
        targets = np.concatenate([targets, missed, np.array([report.worst_plant])])
        # Shrink by the overshoot (at least 1 %, at most 10 %) and try again.
        r *= float(np.clip(radius / report.radius_exact, 0.9, 0.99))
    raise ValueError(
        f"no verified cover within {radius} after {max_rounds} rounds "
        f"(last check {report.radius_exact:.4f}); raise --samples"
    )


def uniform_grid(box: Box, counts: Sequence[int]) -> list[CandidateParams]:
    """Cell-centred uniform grid: `counts[a]` points at the centres of equal cells of axis a."""
    axes = []
    for a, (lo, hi, n) in enumerate(zip(box.lo, box.hi, counts, strict=True)):
        if n < 1:
            raise ValueError(f"grid counts must be >= 1, got {counts!r}")
        vals = lo + (np.arange(n) + 0.5) * (hi - lo) / n
        axes.append(np.round(vals) if a == 3 else vals)
    return to_candidates(np.array(list(itertools.product(*axes))))


@dataclass(frozen=True)
class UniformResult:
    counts: tuple[int, int, int, int]
    equal_counts: int  # smallest n with n points on every (non-degenerate) axis
    check: CoverReport
    evaluated: int

    @property
    def count(self) -> int:
        return int(np.prod(self.counts))


def smallest_uniform(
    box: Box,
    radius: float,
    setup: MetricSetup | None = None,
    samples: int = 2048,
    starts: int = 4,
    max_per_axis: int = 40,
    seed: int = 0,
) -> UniformResult:
    """The cell-centred uniform grid with fewest points whose check is within `radius`."""
    setup = setup or MetricSetup()
    fixed = [lo == hi for lo, hi in zip(box.lo, box.hi, strict=True)]
    evaluated = 0

    def check(counts: tuple[int, ...]) -> CoverReport:
        nonlocal evaluated
        evaluated += 1
        return cover_radius(
            uniform_grid(box, counts), box, setup, samples=samples, starts=starts, seed=seed
        )

    def counts_of(n: int) -> tuple[int, ...]:
        return tuple(1 if f else n for f in fixed)

    n, report = 1, check(counts_of(1))
    while report.radius_exact > radius:
        n += 1
        if n > max_per_axis:
            raise ValueError(
                f"no uniform grid up to {max_per_axis} points per axis reaches {radius}"
            )
        report = check(counts_of(n))
    best, best_report = counts_of(n), report
    improved = True
    while improved:  # per-axis decrements, the largest saving first
        improved = False
        for a in sorted(range(4), key=lambda a: -np.prod(best) / best[a]):
            if best[a] > 1:
                trial = tuple(c - 1 if i == a else c for i, c in enumerate(best))
                r = check(trial)
                if r.radius_exact <= radius:
                    best, best_report, improved = trial, r, True
                    break
    return UniformResult(tuple(best), n, best_report, evaluated)
