"""The control period: a drift-free schedule on a real or simulated clock.

Deadlines are `start + k * period`, never `last wake + period`, so jitter does not accumulate.
A sample that starts more than one period late is an overrun: counted, and the schedule skips
ahead rather than bursting to catch up (a burst would send stale decisions to the muscle).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from drivers.base import Clock, ManualClock


class PeriodicSchedule:
    def __init__(
        self, clock: Clock, period_s: float, on_advance: Callable[[float], None] | None = None
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be positive, got {period_s}")
        self.clock, self.period = clock, period_s
        self.simulated = isinstance(clock, ManualClock)
        self.on_advance = on_advance  # simulated time: what the world does as time passes
        self.start = clock.now()
        self.k = 0
        self.overruns = 0
        self.lateness: list[float] = []  # wake-up minus deadline, per sample [s]

    def deadline(self, k: int | None = None) -> float:
        return self.start + (self.k if k is None else k) * self.period

    def wait_next(self) -> float:
        """Block until the next sample's deadline; returns the time of waking."""
        self.k += 1
        target = self.deadline()
        if self.simulated:
            assert isinstance(self.clock, ManualClock)
            self.clock.advance(max(target - self.clock.now(), 0.0))
            if self.on_advance:
                self.on_advance(target)
            self.lateness.append(0.0)
            return target
        now = self.clock.now()
        if now > target + self.period:
            missed = int((now - target) // self.period)
            self.overruns += missed
            self.k += missed
            target = self.deadline()
        while True:
            remaining = target - self.clock.now()
            if remaining <= 0:
                break
            # sleep most of the way, then a short spin for sub-millisecond wake-up accuracy
            time.sleep(remaining - 0.0005 if remaining > 0.0015 else 0)
        woke = self.clock.now()
        self.lateness.append(woke - target)
        return woke
