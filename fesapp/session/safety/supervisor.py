"""The safety supervisor (safety.md): every limit, checked on every sample, in one place.

It decides, it does not act: the loop asks it about each sample and gets either the pulse widths
it may send or a `SafetyStop` naming the reason, and then puts the rig in the safe state.
- No stimulation unless armed by an explicit therapist start (`arm`).
- No stimulation while the sensor is stale (no new sample for `stale_periods` control periods).
- The angle must stay inside the patient's window; trials and sessions within their lengths.
  Each joint has its own window: the one of its stimulation channel if the limits give that
  channel one, else the limits' window (a multi-joint sample's joint j is the map's channel j).
- Pulse width and current never above the patient's limits; increases at most
  `max_pulse_width_step_us` per sample (decreases are never limited: stopping must not be
  slowed). A clipped value is recorded; sustained clipping or a gross request stops the trial.
  The requests come unclipped from the map (`StimulationMap.pulse_widths`), so the gross-request
  rule holds for every limit; the map's saturation is applied here, after the limit checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drivers.base import AngleSample, JointAngles
from fesapp.session.safety.stimmap import StimulationMap
from fesapp.store.limits import SafetyLimits


class SafetyStop(Exception):
    """The trial must stop now; `kind` is one of the fault kinds of the session."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind, self.detail = kind, detail


@dataclass(frozen=True)
class SupervisorPolicy:
    stale_periods: int = 2
    max_sensor_age_s: float | None = None  # if set, the staleness limit itself (the rig's)
    max_consecutive_clipped: int = 50  # 0.5 s at 100 Hz of asking for more than allowed
    gross_factor: float = 1.5  # a request above 1.5 x the limit stops at once


@dataclass
class ClipRecord:
    """Clipping of one kind on one channel during a trial (aggregated for the event log)."""

    channel: int
    kind: str  # "pulse_limit" | "ramp"
    first_sample: int
    count: int = 0
    max_requested: float = 0.0
    limit: float = 0.0


@dataclass
class SafetySupervisor:
    limits: SafetyLimits
    period_s: float
    stimulation_map: StimulationMap
    frequency_hz: float
    policy: SupervisorPolicy = field(default_factory=SupervisorPolicy)

    def __post_init__(self) -> None:
        lim = self.limits
        if self.frequency_hz > lim.max_frequency_hz:
            raise SafetyStop(
                "limit-violation",
                f"stimulation frequency {self.frequency_hz:g} Hz "
                f"exceeds the patient's limit {lim.max_frequency_hz:g} Hz",
            )
        pw_limit = []
        for c in self.stimulation_map.channels:
            try:
                ch = lim.channel(c.channel)
            except KeyError:
                raise SafetyStop(
                    "limit-violation", f"channel {c.channel} has no limits: it may not stimulate"
                ) from None
            if c.current_mA > ch.max_current_ma:
                raise SafetyStop(
                    "limit-violation",
                    f"channel {c.channel}: current {c.current_mA} mA exceeds the patient's "
                    f"limit {ch.max_current_ma:g} mA",
                )
            pw_limit.append(int(ch.max_pulse_width_us))
        self._pw_limit = pw_limit
        self._saturation = [c.saturation_us for c in self.stimulation_map.channels]
        self._channels = [c.channel for c in self.stimulation_map.channels]
        self._step = int(self.limits.max_pulse_width_step_us)
        # each channel's joint-angle window [rad], and whether it is the channel's own
        own = {c.channel for c in lim.channels if c.angle_min_rad is not None}
        self._windows = [(lim.angle_window(ch), ch in own) for ch in self._channels]
        self.armed = False
        self.begin_trial(0.0)

    # --- arming ---------------------------------------------------------------------------
    def arm(self) -> None:
        """The therapist's explicit start. Nothing is ever sent before it."""
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    # --- per trial --------------------------------------------------------------------------
    def begin_trial(self, now: float) -> None:
        self.trial_start = now
        self.last_pw = [0] * len(self._pw_limit)
        self.clips: dict[tuple[int, str], ClipRecord] = {}
        self._consecutive = 0
        self._last_sample_time: float | None = None

    def check_sensor(
        self, now: float, sample: AngleSample | JointAngles | None
    ) -> float | np.ndarray:
        """The angle to use this sample (a multi-joint rig: every joint's, in joint order), or
        SafetyStop if stale or outside the window. Joint j is held to the window of the map's
        channel j (its own, or the limits' window when the channel has none); a single joint
        to the window of the map's first channel."""
        max_age = self.policy.max_sensor_age_s or self.policy.stale_periods * self.period_s
        if sample is None:
            raise SafetyStop("sensor-timeout", "no angle sample received yet")
        age = now - sample.timestamp
        if age > max_age + 1e-9:
            stale = sample.stalest() if isinstance(sample, JointAngles) else None
            whose = "" if stale is None else f"; the {stale}'s sensor"
            raise SafetyStop(
                "sensor-timeout",
                f"last angle sample is {1e3 * age:.1f} ms old (limit {1e3 * max_age:.0f} ms)"
                f"{whose}",
            )
        if isinstance(sample, JointAngles):
            if len(sample.angles_rad) != len(self._windows):
                # which window is whose is unknown: stop rather than guess
                raise SafetyStop(
                    "limit-violation",
                    f"{len(sample.angles_rad)} joint angles for {len(self._windows)} "
                    "stimulation channels: each joint's angle window is unknown",
                )
            for j, (joint, angle) in enumerate(zip(sample.joints, sample.angles_rad, strict=True)):
                self._in_window(angle, j, joint)
            return np.array(sample.angles_rad)
        self._in_window(sample.angle_rad, 0, None)
        return sample.angle_rad

    def _in_window(self, angle: float, index: int, joint: str | None) -> None:
        """SafetyStop unless `angle` [rad] is inside the window of the map's channel `index`.
        The detail (SI: the screens show it in degrees) names the joint and its own window."""
        if self._windows:
            (lo, hi), own = self._windows[index]
        else:  # no channel at all: the limits' window
            (lo, hi), own = self.limits.angle_window(), False
        if math.isfinite(angle) and lo <= angle <= hi:
            return
        window = f"[{lo:.3f}, {hi:.3f}] rad"
        if own and joint is not None:
            window = f"the {joint} window {window} (channel {self._channels[index]})"
        elif own:
            window = f"the channel {self._channels[index]} window {window}"
        what = "angle" if joint is None else f"{joint} angle"
        raise SafetyStop("angle-out-of-range", f"{what} {angle:.3f} rad outside {window}")

    def check_time(self, now: float, session_start: float) -> None:
        if now - self.trial_start > self.limits.max_trial_s:
            raise SafetyStop("trial-too-long", f"trial exceeded {self.limits.max_trial_s:g} s")
        if now - session_start > self.limits.max_session_s:
            raise SafetyStop(
                "session-too-long", f"session exceeded {self.limits.max_session_s:g} s"
            )

    def clamp(self, sample: int, requested_pw: np.ndarray) -> np.ndarray:
        """The pulse widths that may be sent for this sample (one per channel, int us)."""
        if not self.armed:
            self.last_pw = [0] * len(self._channels)
            return np.zeros(len(self._channels), dtype=np.int64)
        step = self._step
        gross = self.policy.gross_factor
        out = []
        clipped = False
        # Plain Python over the few channels: this runs every 10 ms on the real-time thread.
        for i, (ch, limit, saturation, last) in enumerate(
            zip(self._channels, self._pw_limit, self._saturation, self.last_pw, strict=True)
        ):
            pw = int(requested_pw[i])
            if pw > gross * limit:
                raise SafetyStop(
                    "limit-violation",
                    f"channel {ch}: controller asked for {pw} us, limit {limit} us",
                )
            if pw > limit:
                self._record(ch, "pulse_limit", sample, pw, limit)
                pw, clipped = limit, True
            pw = min(pw, saturation)  # the muscle's saturation: physics, not a violation
            if pw > last + step:
                self._record(ch, "ramp", sample, pw, last + step)
                pw = last + step
            out.append(pw)
        self._consecutive = self._consecutive + 1 if clipped else 0
        if self._consecutive > self.policy.max_consecutive_clipped:
            raise SafetyStop(
                "limit-violation",
                f"the controller asked for more than the pulse "
                f"limit for {self._consecutive} samples in a row",
            )
        self.last_pw = out
        return np.array(out, dtype=np.int64)

    def _record(self, channel: int, kind: str, sample: int, requested: float, limit: float) -> None:
        rec = self.clips.setdefault((channel, kind), ClipRecord(channel, kind, sample))
        rec.count += 1
        rec.max_requested = max(rec.max_requested, float(requested))
        rec.limit = float(limit)
