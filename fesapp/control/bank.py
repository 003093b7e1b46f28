"""The candidate bank: a list of candidate parameter sets, grouped by shared dynamics.

Candidates that differ only in T share G (emmilc.md section 2), so the bank keeps the distinct
dynamics (zeta, omega, k) and the distinct T values once, with index maps from each candidate.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from fesapp.control.plant import CandidateParams

GRID_KEYS = ("zeta", "omega", "k", "T")


class GridError(ValueError):
    """A candidate grid that cannot be used, with the reason."""


class TooManyCandidates(GridError):
    """A bank above the size limit (memory and time grow with it); the limit can be lifted."""


def check_size(count: int, max_candidates: int | None, source: str = "the grid") -> None:
    """Refuse `count` candidates above `max_candidates` (None: no limit) before building them."""
    if max_candidates is not None and count > max_candidates:
        raise TooManyCandidates(
            f"{source} has {count:,} candidates, above the limit of {max_candidates:,} "
            f"(memory and time grow with the bank); lift it with --max-candidates {count}"
        )


def grid_candidates(
    grid: Mapping[str, Iterable[float]], max_candidates: int | None = None
) -> list[CandidateParams]:
    """The product grid, in the order zeta, omega, k, T (T varies fastest)."""
    missing = [key for key in GRID_KEYS if key not in grid]
    if missing:
        raise GridError(f"grid lacks {', '.join(missing)}; it needs all of {', '.join(GRID_KEYS)}")
    unknown = sorted(set(grid) - set(GRID_KEYS))
    if unknown:
        raise GridError(f"grid has unknown keys {', '.join(unknown)}")
    axes = {}
    for key in GRID_KEYS:
        values = grid[key]
        if isinstance(values, str | bytes) or not isinstance(values, Iterable):
            raise GridError(f"grid[{key!r}] must be a list of numbers, got {values!r}")
        values = list(values)
        if not values:
            raise GridError(f"grid[{key!r}] is empty")
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in values):
            raise GridError(f"grid[{key!r}] must hold numbers only, got {values!r}")
        if len(set(values)) != len(values):
            raise GridError(f"grid[{key!r}] has repeated values: {values!r}")
        axes[key] = values
    check_size(int(np.prod([len(v) for v in axes.values()], dtype=float)), max_candidates)
    try:
        return [
            CandidateParams(z, w, k, int(T) if float(T).is_integer() else T)
            for z, w, k, T in itertools.product(*(axes[key] for key in GRID_KEYS))
        ]
    except ValueError as exc:
        raise GridError(f"grid has an invalid value: {exc}") from exc


@dataclass(frozen=True)
class CandidateBank:
    """Candidates with their shared-dynamics structure.

    - `dynamics[d]` = (zeta, omega, k) of distinct dynamics d; `dyn_index[i]` maps candidate i.
    - `durations[j]` = distinct T values; `T_index[i]` maps candidate i.
    """

    candidates: tuple[CandidateParams, ...]
    dynamics: tuple[tuple[float, float, float], ...] = field(init=False)
    durations: tuple[int, ...] = field(init=False)
    dyn_index: np.ndarray = field(init=False, repr=False)
    T_index: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.candidates:
            raise GridError("the candidate bank is empty")
        dyn: dict[tuple[float, float, float], int] = {}
        dur: dict[int, int] = {}
        di = np.empty(len(self.candidates), dtype=np.intp)
        ti = np.empty(len(self.candidates), dtype=np.intp)
        for i, c in enumerate(self.candidates):
            di[i] = dyn.setdefault(c.dynamics, len(dyn))
            ti[i] = dur.setdefault(int(c.T), len(dur))
        object.__setattr__(self, "dynamics", tuple(dyn))
        object.__setattr__(self, "durations", tuple(dur))
        object.__setattr__(self, "dyn_index", di)
        object.__setattr__(self, "T_index", ti)

    @classmethod
    def from_grid(
        cls, grid: Mapping[str, Iterable[float]], max_candidates: int | None = None
    ) -> CandidateBank:
        return cls(tuple(grid_candidates(grid, max_candidates)))

    def __len__(self) -> int:
        return len(self.candidates)

    def __getitem__(self, i: int) -> CandidateParams:
        return self.candidates[i]

    @property
    def k(self) -> np.ndarray:
        """CNS gain of every candidate, (M,): it scales both G and the voluntary effort H."""
        return np.array([c.k for c in self.candidates])


def candidates_from_json(
    data: object, source: str = "candidate data", max_candidates: int | None = None
) -> list[CandidateParams]:
    """Candidates from parsed JSON: a grid `{"zeta": [...], ...}`, a scenario holding one under
    `"grid"`, or a list of `{"zeta", "omega", "k", "T"}` objects (any set, not only a product)."""
    if isinstance(data, dict) and "grid" in data:
        data = data["grid"]
    if isinstance(data, dict):
        try:
            return grid_candidates(data, max_candidates)
        except TooManyCandidates as exc:
            raise TooManyCandidates(f"{source}: {exc}") from exc
        except GridError as exc:
            raise GridError(f"{source}: {exc}") from exc
    if not isinstance(data, list) or not data:
        raise GridError(f"{source} must be a grid object or a non-empty list of candidates")
    check_size(len(data), max_candidates, source)
    out = []
    for n, item in enumerate(data):
        if not isinstance(item, dict) or sorted(item) != sorted(GRID_KEYS):
            raise GridError(f"{source}: candidate {n} must have exactly the keys {GRID_KEYS}")
        values = [item[k] for k in GRID_KEYS]
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in values):
            raise GridError(f"{source}: candidate {n} must hold numbers only, got {item!r}")
        try:
            out.append(CandidateParams(item["zeta"], item["omega"], item["k"], item["T"]))
        except ValueError as exc:
            raise GridError(f"{source}: candidate {n}: {exc}") from exc
    if len(set(out)) != len(out):
        raise GridError(f"{source} lists a candidate twice")
    return out
