"""Switching logic (emmilc.md section 5, paper Table I): argmin of the residuals with a dwell."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def argmin_lowest(residuals: np.ndarray) -> int:
    """`q_f = argmin_i r_i`; ties go to the lowest index (numpy's argmin does exactly that)."""
    r = np.asarray(residuals, dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ValueError("residuals must be a non-empty vector")
    if np.isnan(r).any():
        raise ValueError("residuals contain NaN: the data of this trial is not usable")
    return int(np.argmin(r))


@dataclass(frozen=True)
class Selection:
    """The switching signal after trial k: `q` selects controller and reference for trial k+1."""

    trial: int
    q_f: int
    q: int
    switched: bool
    last_switch: int


def select(trial: int, residuals: np.ndarray, previous: Selection | None, dwell: int) -> Selection:
    """`q(k) = q_f(k)` if `k - k_s >= dwell`, else `q(k-1)`; the first selection (after trial
    1, `previous` None) is always taken with `k_s = 1`, and is not counted as a switch."""
    if dwell < 1:
        raise ValueError(f"dwell must be >= 1 trial, got {dwell}")
    q_f = argmin_lowest(residuals)
    if previous is None:
        return Selection(trial, q_f, q_f, switched=False, last_switch=trial)
    if trial <= previous.trial:
        raise ValueError(f"trial {trial} does not follow trial {previous.trial}")
    if q_f != previous.q and trial - previous.last_switch >= dwell:
        return Selection(trial, q_f, q_f, switched=True, last_switch=trial)
    return Selection(trial, q_f, previous.q, switched=False, last_switch=previous.last_switch)
