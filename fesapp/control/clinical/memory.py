"""Steps 1-2: the estimator's memory (the segment since the last change) and its residuals."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fesapp.control.clinical.estimate import Trial


def bounded_memory(memory: tuple[Trial, ...], window: int, anchor: int) -> tuple[Trial, ...]:
    """Step 1. The segment's first `anchor` trials and its last `window`: right after a change
    the input is far from converged, and those trials are what separates k from the dynamics
    (with a converged input every model explains the data about equally); the recent ones
    follow drift."""
    if len(memory) <= anchor + window:
        return memory
    return (*memory[:anchor], *memory[-window:])


def segment_residuals(memory: Sequence[Trial]) -> np.ndarray:
    """Step 2. `r_i = sum of inc_i over the memory`: the paper's residual (Theorem 2), with
    finite memory."""
    return np.sum([m.inc for m in memory], axis=0)
