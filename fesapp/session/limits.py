"""Safety limits: the device's (RehaStim2) and the patient's (stored, versioned, audited).

The session works on this plain value; the store maps its versioned rows to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# RehaStim2 device limits (hardware.md, safety.md).
DEVICE_MAX_CURRENT_MA = 130
DEVICE_MIN_PULSE_US = 20  # a non-zero pulse shorter than this is raised to 20 us by the firmware
DEVICE_MAX_PULSE_US = 500
DEVICE_MIN_FREQUENCY_HZ = 1.0
DEVICE_MAX_FREQUENCY_HZ = 50.0
DEVICE_CHANNELS = 8


class LimitError(ValueError):
    """A limit outside what the device allows, or inconsistent limits; names the field."""


@dataclass(frozen=True)
class SafetyLimits:
    """Per-patient limits. Channel-indexed values are dicts {channel (1-8): value}."""

    max_current_mA: dict[int, int]
    max_pulse_us: dict[int, int]
    max_frequency_hz: float
    max_pulse_step_us: int  # largest pulse-width change from one sample to the next (ramp)
    angle_min_rad: float
    angle_max_rad: float
    max_trial_s: float
    max_session_s: float
    version: int | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not self.max_current_mA or set(self.max_current_mA) != set(self.max_pulse_us):
            raise LimitError("max_current_mA and max_pulse_us must cover the same channels")
        for ch, value in self.max_current_mA.items():
            if not 1 <= ch <= DEVICE_CHANNELS:
                raise LimitError(f"channel {ch} does not exist (1-{DEVICE_CHANNELS})")
            if not 0 <= value <= DEVICE_MAX_CURRENT_MA:
                raise LimitError(
                    f"max_current_mA[{ch}] = {value} mA is outside the device's "
                    f"0-{DEVICE_MAX_CURRENT_MA} mA"
                )
        for ch, value in self.max_pulse_us.items():
            if not (value == 0 or DEVICE_MIN_PULSE_US <= value <= DEVICE_MAX_PULSE_US):
                raise LimitError(
                    f"max_pulse_us[{ch}] = {value} us must be 0 or "
                    f"{DEVICE_MIN_PULSE_US}-{DEVICE_MAX_PULSE_US} us"
                )
        if not DEVICE_MIN_FREQUENCY_HZ <= self.max_frequency_hz <= DEVICE_MAX_FREQUENCY_HZ:
            raise LimitError(
                f"max_frequency_hz = {self.max_frequency_hz} is outside the "
                f"device's {DEVICE_MIN_FREQUENCY_HZ:g}-{DEVICE_MAX_FREQUENCY_HZ:g} Hz"
            )
        if not 1 <= self.max_pulse_step_us <= DEVICE_MAX_PULSE_US:
            raise LimitError(
                f"max_pulse_step_us = {self.max_pulse_step_us} must be 1-{DEVICE_MAX_PULSE_US} us"
            )
        if not (
            math.isfinite(self.angle_min_rad)
            and math.isfinite(self.angle_max_rad)
            and self.angle_min_rad < self.angle_max_rad
        ):
            raise LimitError(
                f"the joint-angle window [{self.angle_min_rad}, "
                f"{self.angle_max_rad}] rad is empty or not finite"
            )
        if not 0 < self.max_trial_s <= self.max_session_s:
            raise LimitError("need 0 < max_trial_s <= max_session_s")

    @classmethod
    def conservative(cls, channels: tuple[int, ...] = (1,)) -> SafetyLimits:
        """Defaults for a new patient: low current, moderate pulse, elbow window 0-150 deg."""
        return cls(
            max_current_mA=dict.fromkeys(channels, 30),
            max_pulse_us=dict.fromkeys(channels, 300),
            max_frequency_hz=40.0,
            max_pulse_step_us=20,
            angle_min_rad=-0.35,
            angle_max_rad=2.6,
            max_trial_s=10.0,
            max_session_s=3600.0,
        )
