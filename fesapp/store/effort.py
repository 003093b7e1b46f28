"""Checks of a trial's scalar values before they are stored: numbers, indices, flags, and the
clinical-mode columns (the patient's own effort k, the assistance of a check trial)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fesapp.store.errors import InvalidData


def optional_float(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise InvalidData(f"{name} must be a number or None, got {value!r}")
    return float(value)


def _optional_index(name: str, value: int | None) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise InvalidData(f"{name} must be a trial index >= 0 or None, got {value!r}")
    return int(value)


def _optional_bool(name: str, value: bool | None) -> bool | None:
    if value is None:
        return None
    if not isinstance(value, bool | np.bool_):
        raise InvalidData(f"{name} must be true, false or None, got {value!r}")
    return bool(value)


def effort_columns(record: Any) -> dict[str, Any]:
    """The clinical-mode columns of a trial, checked (a k and its error are finite, the
    assistance a fraction)."""
    cols = {
        "k_shown": optional_float("k_shown", record.k_shown),
        "k_se": optional_float("k_se", record.k_se),
        "k_uncertain": _optional_bool("k_uncertain", record.k_uncertain),
        "k_measured_trial": _optional_index("k_measured_trial", record.k_measured_trial),
        "check_trial": _optional_bool("check_trial", record.check_trial),
        "assistance": optional_float("assistance", record.assistance),
        "stim_effect": optional_float("stim_effect", getattr(record, "stim_effect", None)),
    }
    for name in ("k_shown", "k_se", "assistance", "stim_effect"):
        if cols[name] is not None and not math.isfinite(cols[name]):
            raise InvalidData(f"{name} must be finite, got {cols[name]!r}")
    if cols["k_se"] is not None and cols["k_se"] < 0:
        raise InvalidData(f"k_se is a standard error and cannot be negative, got {cols['k_se']}")
    if cols["assistance"] is not None and not 0 <= cols["assistance"] <= 1:
        raise InvalidData(f"assistance must be a fraction in [0, 1], got {cols['assistance']}")
    if cols["stim_effect"] is not None and not cols["stim_effect"] > 0:
        raise InvalidData(f"stim_effect must be positive, got {cols['stim_effect']}")
    return cols
