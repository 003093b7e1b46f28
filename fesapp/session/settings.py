"""A session's timing settings and the sensor-staleness limit (validated)."""

from __future__ import annotations

from dataclasses import dataclass

REALTIME_SWITCH_INTERVAL_S = 0.0005  # the GIL hand-over interval on the real clock
SETTLE_PERIODS = 10  # real clock: longest wait for the reset arm's angle before a trial


# The sensor-staleness limit. The encoder sends an angle every period (10 ms); the loop drains
# the bus each sample and takes a sample's age from its frame's receive timestamp. An angle 30 ms
# old while the pulse width is held (at most one ramp step per period) is no hazard: the elbow
# moves a few hundredths of a radian in that time. A sensor silent for 100 ms is: the controller
# would stimulate blind for 10 periods. 50 ms stops well before that and lets 4 frames in a row be
# late or lost (a busy bus, a late wake-up) without aborting a therapy trial.
SENSOR_STALE_DEFAULT_S = 0.05
SENSOR_STALE_MAX_S = 0.1


@dataclass(frozen=True)
class SessionSettings:
    period_s: float = 0.01
    frequency_hz: float = 25.0
    reset_interval_s: float = 1.0  # rest between trials (simulated time in simulated runs)
    rearm_pause_s: float = 2.0  # headless automatic re-arm waits this long after a fault
    sensor_stale_s: float = SENSOR_STALE_DEFAULT_S  # oldest angle the loop may act on

    def __post_init__(self) -> None:
        validate_sensor_stale(self.sensor_stale_s, self.period_s)


def validate_sensor_stale(stale_s: float, period_s: float) -> None:
    """The staleness limit must exceed one period (every sample is at least a period old at
    worst) and must not exceed the 100 ms at which a silent sensor is a hazard."""
    if not (isinstance(stale_s, int | float) and period_s < stale_s <= SENSOR_STALE_MAX_S):
        raise ValueError(
            f"sensor staleness limit must be more than one control period "
            f"({1e3 * period_s:g} ms) and at most {1e3 * SENSOR_STALE_MAX_S:g} ms, "
            f"got {stale_s!r} s"
        )
