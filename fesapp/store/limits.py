"""Per-patient safety limits as a validated value object, checked against the device limits.

The store keeps limits versioned (one row per version, never updated in place); this module is
the plain-Python form that the session's safety supervisor and the TUI use. Units are SI-like
and spelled out in the names: mA, us (microseconds), Hz, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

# RehaStim2 device limits (safety.md): current 0-130 mA, pulse width 0 or 20-500 us, 1-50 Hz.
DEVICE_MAX_CURRENT_MA = 130.0
DEVICE_MIN_PULSE_WIDTH_US = 20.0  # besides 0 (= off)
DEVICE_MAX_PULSE_WIDTH_US = 500.0
DEVICE_MIN_FREQUENCY_HZ = 1.0
DEVICE_MAX_FREQUENCY_HZ = 50.0
DEVICE_CHANNELS = range(1, 9)  # channels 1-8 (modules A: 1-4, B: 5-8)


class LimitsError(ValueError):
    """Limits that are outside the device limits or inconsistent; the message names the field."""


@dataclass(frozen=True)
class ChannelLimit:
    """Maximum current and pulse width on one stimulator channel (1-8)."""

    channel: int
    max_current_ma: float
    max_pulse_width_us: float


@dataclass(frozen=True)
class SafetyLimits:
    """A patient's limits. `channels` lists the channels that may stimulate at all."""

    channels: tuple[ChannelLimit, ...]
    max_frequency_hz: float
    max_pulse_width_step_us: float  # ramp: largest pulse-width change from one sample to the next
    angle_min_rad: float
    angle_max_rad: float
    max_trial_s: float
    max_session_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(sorted(self.channels, key=lambda c: c.channel)))
        validate_limits(self)

    def channel(self, channel: int) -> ChannelLimit:
        for limit in self.channels:
            if limit.channel == channel:
                return limit
        raise KeyError(f"channel {channel} has no limits (it may not stimulate)")

    def flat(self) -> dict[str, float]:
        """Field name -> value, one entry per scalar (channel fields as `channel[N].field`).

        The audit log records one row per changed key of this mapping.
        """
        out: dict[str, float] = {}
        for ch in self.channels:
            out[f"channel[{ch.channel}].max_current_ma"] = ch.max_current_ma
            out[f"channel[{ch.channel}].max_pulse_width_us"] = ch.max_pulse_width_us
        for f in fields(self):
            if f.name != "channels":
                out[f.name] = getattr(self, f.name)
        return out


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LimitsError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def validate_limits(limits: SafetyLimits) -> None:
    """Raise LimitsError with a specific message for the first offending field."""
    if not limits.channels:
        raise LimitsError("limits need at least one channel")
    seen: set[int] = set()
    for ch in limits.channels:
        if isinstance(ch.channel, bool) or not isinstance(ch.channel, int):
            raise LimitsError(f"channel must be an integer 1-8, got {ch.channel!r}")
        if ch.channel not in DEVICE_CHANNELS:
            raise LimitsError(f"channel {ch.channel} does not exist; the stimulator has 1-8")
        if ch.channel in seen:
            raise LimitsError(f"channel {ch.channel} is listed twice")
        seen.add(ch.channel)
        current = _number(f"channel {ch.channel} max current", ch.max_current_ma)
        if not 0 <= current <= DEVICE_MAX_CURRENT_MA:
            raise LimitsError(
                f"channel {ch.channel} max current {current:g} mA is outside the device range "
                f"0-{DEVICE_MAX_CURRENT_MA:g} mA"
            )
        width = _number(f"channel {ch.channel} max pulse width", ch.max_pulse_width_us)
        if not (width == 0 or DEVICE_MIN_PULSE_WIDTH_US <= width <= DEVICE_MAX_PULSE_WIDTH_US):
            raise LimitsError(
                f"channel {ch.channel} max pulse width {width:g} us is outside the device range "
                f"(0, or {DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us)"
            )
    freq = _number("max stimulation frequency", limits.max_frequency_hz)
    if not DEVICE_MIN_FREQUENCY_HZ <= freq <= DEVICE_MAX_FREQUENCY_HZ:
        raise LimitsError(
            f"max stimulation frequency {freq:g} Hz is outside the device range "
            f"{DEVICE_MIN_FREQUENCY_HZ:g}-{DEVICE_MAX_FREQUENCY_HZ:g} Hz"
        )
    step = _number("max pulse-width change per sample", limits.max_pulse_width_step_us)
    if not 0 < step <= DEVICE_MAX_PULSE_WIDTH_US:
        raise LimitsError(
            f"max pulse-width change per sample {step:g} us must be above 0 and at most "
            f"{DEVICE_MAX_PULSE_WIDTH_US:g} us"
        )
    lo = _number("joint-angle window minimum", limits.angle_min_rad)
    hi = _number("joint-angle window maximum", limits.angle_max_rad)
    if not lo < hi:
        raise LimitsError(f"joint-angle window minimum {lo:g} rad must be below its maximum {hi:g}")
    if not (-2 * math.pi <= lo and hi <= 2 * math.pi):
        raise LimitsError(f"joint-angle window {lo:g}..{hi:g} rad exceeds one turn (2 pi)")
    trial = _number("max trial length", limits.max_trial_s)
    session = _number("max session length", limits.max_session_s)
    if not trial > 0:
        raise LimitsError(f"max trial length must be positive, got {trial:g} s")
    if not session >= trial:
        raise LimitsError(
            f"max session length {session:g} s must be at least the max trial length {trial:g} s"
        )
