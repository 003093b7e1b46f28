"""What a therapist reads: SI values (radians, samples, nC) as degrees, seconds and uC.

Stored and computed values stay SI (radians; the paper's error 2-norm over a trial's samples).
Screens, reports and exported tables convert here, at the edge, so they agree with each other.
No Textual or matplotlib here: the TUI and the reports share these helpers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

DEG = "°"


def deg(rad: float) -> float:
    """Radians -> degrees."""
    return math.degrees(rad)


def deg_array(rad: np.ndarray) -> np.ndarray:
    """An array of radians -> degrees (a new float array)."""
    return np.degrees(np.asarray(rad, dtype=float))


def rms_from_norm(norm: float | None, samples: int, channels: int = 1) -> float | None:
    """The paper's error 2-norm over `samples` x `channels` values -> the RMS error, same unit.

    ‖e‖₂ = sqrt(sum e²), so RMS = ‖e‖₂ / sqrt(n). None stays None (no error computed)."""
    if norm is None:
        return None
    n = samples * channels
    if n <= 0:
        return None
    return float(norm) / math.sqrt(n)


def rms_deg(norm_rad: float | None, samples: int, channels: int = 1) -> float | None:
    """The paper's error 2-norm [rad] over a trial -> its RMS error in degrees."""
    rms = rms_from_norm(norm_rad, samples, channels)
    return None if rms is None else deg(rms)


def fmt_deg(rad: float | None, digits: int = 1) -> str:
    """'12.3°' from radians; '' for None."""
    return "" if rad is None else f"{deg(rad):.{digits}f}{DEG}"


def fmt_rms_deg(norm_rad: float | None, samples: int, channels: int = 1) -> str:
    """The per-trial error as a therapist reads it: RMS in degrees, e.g. '3.4°'."""
    value = rms_deg(norm_rad, samples, channels)
    return "" if value is None else f"{value:.1f}{DEG}"


def seconds(samples: int | float, period_s: float) -> float:
    """A number of control samples -> seconds."""
    return float(samples) * period_s


def fmt_seconds(value_s: float | None, digits: int = 1) -> str:
    return "" if value_s is None else f"{value_s:.{digits}f} s"


def uc(charge_nc: float | None) -> float | None:
    """Charge nC -> uC."""
    return None if charge_nc is None else float(charge_nc) / 1000.0


def fmt_uc(charge_nc: float | None) -> str:
    """Charge as '10 610 uC'-style plain text: whole uC above 100, else 3 significant digits."""
    value = uc(charge_nc)
    if value is None:
        return ""
    return f"{value:.0f} uC" if abs(value) >= 100 else f"{value:.3g} uC"


def model_params_text(
    zeta: float, omega: float, k: float, T_samples: int | float, period_s: float
) -> str:
    """The selected model as the paper names it: 'ζ 0.7 · ω 5 rad/s · k 0.3 · T 3.0 s'."""
    # 3 significant digits: a fitted model (clinical mode) is not known to 6 digits
    T_s = seconds(T_samples, period_s)
    return f"ζ {zeta:.3g} · ω {omega:.3g} rad/s · k {k:.3g} · T {T_s:.2f} s"


def model_params_short(
    zeta: float, omega: float, k: float, T_samples: int | float, period_s: float
) -> str:
    """The same for a table cell: 'ζ 0.7, ω 5, k 0.3, T 3.0 s' (ω in rad/s, named in the header)."""
    return f"ζ {zeta:.3g}, ω {omega:.3g}, k {k:.3g}, T {seconds(T_samples, period_s):.2f} s"


def period_of(config: Mapping[str, Any] | None, default: float = 0.01) -> float:
    """The control sample period [s] recorded in a session configuration ('task': {'Ts'})."""
    task = (config or {}).get("task") or {}
    value = task.get("Ts") if isinstance(task, Mapping) else None
    return float(value) if isinstance(value, int | float) and value > 0 else default
