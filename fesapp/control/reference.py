"""References `B_i r~`: minimum-jerk (Flash & Hogan) movements to the motion kernel `r~`."""

from __future__ import annotations

import numpy as np


def minimum_jerk(kernel: np.ndarray | float, T: int, N: int) -> np.ndarray:
    """Minimum-jerk from 0 to `kernel` over `T` samples, held after. Shape (N, channels).

    `s = clip(t / T, 0, 1)`, `ref(t) = r~ (10 s^3 - 15 s^4 + 6 s^5)` for t = 0..N-1."""
    if T < 1:
        raise ValueError(f"movement duration T must be >= 1 sample, got {T!r}")
    r = np.atleast_1d(np.asarray(kernel, dtype=float))
    s = np.clip(np.arange(N) / T, 0.0, 1.0)
    shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    return shape[:, None] * r[None, :]
