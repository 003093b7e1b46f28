"""Stimulation calibration: a slow pulse-width ramp at fixed current, patient relaxed.

It finds the motor threshold (the pulse width at which the joint first moves) and the pulse
width for the target movement, and from two points in the linear part of the response the
map's threshold and gain. The ramp runs through the ordinary trial loop, so every limit, the
e-stop and every fault path apply to it unchanged; it ends early once the target is reached.

The gain ties pulse width to the model input u: statically the candidate plants move by
`u / (1 + k)`, so reaching the target `r~` takes `u* = r~ (1 + k_nominal)` with `k_nominal` the
bank's median CNS gain. A wrong `k_nominal` scales all inputs; the learning absorbs it, and the
residual bank sees only the applied inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesapp.session.stimmap import DEVICE_MIN_PULSE_US, ChannelCalibration

MOVED_RAD = 0.05  # the joint "moves" once it is this far from rest
LOW, HIGH = 0.25, 0.75  # fit points, as fractions of the target angle


@dataclass(frozen=True)
class RampResult:
    motor_threshold_us: int | None
    target_us: int | None  # None: the target was not reached within the limits
    threshold_us: float  # the map's threshold (fitted)
    gain_us: float  # the map's gain [us per unit of u]
    reached_rad: float
    status: str = "complete"  # the ramp's run: "complete" | "aborted" (a fault, the e-stop)
    abort_kind: str | None = None
    abort_detail: str | None = None

    def as_dict(self) -> dict[str, float | int | None]:
        return {
            "motor_threshold_us": self.motor_threshold_us,
            "target_us": self.target_us,
            "threshold_us": self.threshold_us,
            "gain_us": self.gain_us,
            "reached_rad": self.reached_rad,
        }


class RampStepper:
    """Plays the part of the controller during the ramp: u is the pulse width itself (the ramp
    runs with a unit map: threshold 0, gain 1 us per unit)."""

    def __init__(
        self,
        rate_us_per_s: float,
        period_s: float,
        max_us: float,
        target_rad: float,
        hold_s: float = 0.5,
    ) -> None:
        self.rate = rate_us_per_s * period_s
        self.max_us, self.target = float(max_us), float(target_rad)
        self.hold_samples = round(hold_s / period_s)
        self.rest: float | None = None
        self.motor_threshold: int | None = None
        self.points: dict[float, tuple[float, float]] = {}  # fraction -> (angle, pw)
        self.reached = 0.0
        self.at_max = 0
        self.done = False

    def input(self, t: int) -> np.ndarray:
        return np.array([min(DEVICE_MIN_PULSE_US + self.rate * t, self.max_us)])

    def update(self, t: int, u_applied: np.ndarray, y: np.ndarray) -> None:
        angle, pw = float(y[0]), float(u_applied[0])
        if self.rest is None:
            self.rest = angle
        moved = angle - self.rest
        self.reached = max(self.reached, moved)
        if self.motor_threshold is None and moved >= MOVED_RAD:
            self.motor_threshold = round(pw)
        for frac in (LOW, HIGH):
            if frac not in self.points and moved >= frac * self.target:
                self.points[frac] = (moved, pw)
        if moved >= self.target:
            self.done = True
        self.at_max = self.at_max + 1 if pw >= self.max_us else 0
        if self.at_max >= self.hold_samples:
            self.done = True  # the limit is reached: the target is out of reach

    def result(self, k_nominal: float, fallback: ChannelCalibration) -> RampResult:
        if len(self.points) == 2:
            (a1, p1), (a2, p2) = self.points[LOW], self.points[HIGH]
            gain = (p2 - p1) / ((a2 - a1) * (1.0 + k_nominal))
            threshold = max(p1 - gain * a1 * (1.0 + k_nominal), 0.0)
        else:  # not enough movement for a fit: keep the configured map
            gain, threshold = fallback.gain_us, fallback.threshold_us
        target = round(threshold + gain * self.target * (1.0 + k_nominal))
        reached = self.reached >= self.target
        return RampResult(
            self.motor_threshold,
            target if reached else None,
            float(threshold),
            float(gain),
            float(self.reached),
        )
