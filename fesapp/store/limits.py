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


# Sane clinical bounds, beyond the device's (a limit outside them is a typing error, not a
# prescription): an elbow moves within half a turn; a trial is a movement of seconds; a session
# is at most an afternoon; a channel that may stimulate has some current.
MIN_CURRENT_MA = 1.0  # a channel with a pulse width limit needs at least this (else: 0 and 0)
MAX_TRIAL_S = 60.0
MAX_SESSION_S = 4 * 3600.0
ANGLE_BOUND_RAD = math.pi

# The joints a channel's muscle may move (`ChannelLimit.joint`): the names of the session's joint
# catalogue (fesapp.session.joints, the reach3 scenario; tests/store/test_channel_joints.py checks
# they agree). A constant here: the store does not import the session layer.
JOINT_NAMES = ("shoulder", "elbow", "wrist")


class LimitsError(ValueError):
    """Limits outside the device ranges, the clinical bounds, or inconsistent. `errors` lists
    every problem of the limits set (one sentence each, naming the field); the message joins
    them, so a therapist fixes them all at once."""

    def __init__(self, errors: str | list[str]) -> None:
        self.errors = [errors] if isinstance(errors, str) else list(errors)
        super().__init__("; ".join(self.errors))


@dataclass(frozen=True)
class ChannelLimit:
    """Maximum current and pulse width on one stimulator channel (1-8), optionally the
    joint-angle window of the joint that channel's muscle moves [rad] (both ends or neither;
    None: the limits' own window applies to that joint), and optionally which joint that is
    (`joint`, one of JOINT_NAMES, each named by at most one channel of a limits set).

    A session puts a joint on the channel naming it (fesapp.session.joints.joint_channels), so
    a window set for the wrist holds the wrist whatever order the joints are typed in."""

    channel: int
    max_current_ma: float
    max_pulse_width_us: float
    angle_min_rad: float | None = None
    angle_max_rad: float | None = None
    joint: str | None = None

    @property
    def has_window(self) -> bool:
        """Whether this channel has a joint-angle window of its own."""
        return self.angle_min_rad is not None or self.angle_max_rad is not None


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

    def angle_window(self, channel: int | None = None) -> tuple[float, float]:
        """The joint-angle window [rad] of the joint that `channel` drives: the channel's own
        window if it has one, else these limits' window (also for None or a channel without
        limits)."""
        for limit in self.channels:
            lo, hi = limit.angle_min_rad, limit.angle_max_rad
            if limit.channel == channel and lo is not None and hi is not None:
                return (lo, hi)
        return (self.angle_min_rad, self.angle_max_rad)

    def angle_span(self) -> tuple[float, float]:
        """The smallest range holding every window (these limits' and each channel's) [rad]:
        what a plot of any joint's angle needs."""
        windows = [self.angle_window(c.channel) for c in self.channels]
        windows.append((self.angle_min_rad, self.angle_max_rad))
        return (min(w[0] for w in windows), max(w[1] for w in windows))

    def channel_of(self, joint: str) -> int | None:
        """The channel whose limits name `joint` (None: no channel does)."""
        for limit in self.channels:
            if limit.joint == joint:
                return limit.channel
        return None

    def flat(self) -> dict[str, float | str]:
        """Field name -> value, one entry per scalar (channel fields as `channel[N].field`; a
        channel's angle window and its joint only when it has them). Every value is a number
        but a channel's joint, a name (`channel[N].joint`: "wrist").

        The audit log records one row per changed key of this mapping (a joint as its name in
        JSON text, as every audit value; a joint cleared: the key goes, the new value is NULL).
        """
        out: dict[str, float | str] = {}
        for ch in self.channels:
            out[f"channel[{ch.channel}].max_current_ma"] = ch.max_current_ma
            out[f"channel[{ch.channel}].max_pulse_width_us"] = ch.max_pulse_width_us
            for name in ("angle_min_rad", "angle_max_rad"):
                if getattr(ch, name) is not None:
                    out[f"channel[{ch.channel}].{name}"] = getattr(ch, name)
            if getattr(ch, "joint", None) is not None:
                out[f"channel[{ch.channel}].joint"] = ch.joint  # type: ignore[assignment]
        for f in fields(self):
            if f.name != "channels":
                out[f.name] = getattr(self, f.name)
        return out


def _number(name: str, value: object, errors: list[str]) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        errors.append(f"{name} must be a finite number, got {value!r}")
        return None
    return float(value)


def validate_limits(limits: SafetyLimits) -> None:
    """Raise LimitsError listing every offending field (see `limits_errors`)."""
    errors = limits_errors(limits)
    if errors:
        raise LimitsError(errors)


def limits_errors(limits: SafetyLimits) -> list[str]:
    """Every problem of a limits set against the device ranges (vendor protocol: current
    0-130 mA, pulse width 0 or 20-500 us, 1-50 Hz) and the clinical bounds above."""
    return [p.message for p in limit_problems(limits)]


@dataclass(frozen=True)
class LimitProblem:
    """One problem of a limits set: the `flat()` key of the field to change (None when no single
    field fixes it, e.g. a duplicated channel), the sentence, and what the field may be."""

    field: str | None
    message: str
    allowed: str


_ALLOWED = {
    "max_current_ma": f"0 (off) or {MIN_CURRENT_MA:g}-{DEVICE_MAX_CURRENT_MA:g} mA",
    "max_pulse_width_us": (
        f"0 (off) or {DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us"
    ),
    "max_frequency_hz": f"{DEVICE_MIN_FREQUENCY_HZ:g}-{DEVICE_MAX_FREQUENCY_HZ:g} Hz",
    "max_pulse_width_step_us": f"{DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us",
    "angle_min_rad": f"-{ANGLE_BOUND_RAD:.4f} to {ANGLE_BOUND_RAD:.4f} rad, below angle_max_rad",
    "angle_max_rad": f"-{ANGLE_BOUND_RAD:.4f} to {ANGLE_BOUND_RAD:.4f} rad, above angle_min_rad",
    "angle_window": (
        f"MIN..MAX in degrees, each within +-{math.degrees(ANGLE_BOUND_RAD):.0f}, MIN below MAX; "
        "or none (the limits' own window applies)"
    ),
    "joint": f"{', '.join(JOINT_NAMES)}, or none; each joint on at most one channel",
    "max_trial_s": f"above 0 and at most {MAX_TRIAL_S:g} s and max_session_s",
    "max_session_s": f"max_trial_s to {MAX_SESSION_S:g} s",
}


def allowed_range(field: str) -> str:
    """What the limits field `field` (a `SafetyLimits.flat()` key) may be, in its unit."""
    return _ALLOWED.get(field.rpartition(".")[2], "see the limits editor")


def _deg(value: float) -> str:
    return f"{round(math.degrees(value), 2):g}°"


def channel_window_errors(ch: ChannelLimit) -> list[str]:
    """The problems of one channel's own joint-angle window (none when it has none): both ends
    or neither, finite, the minimum below the maximum, each within half a turn. In degrees, as
    the window is typed."""
    lo_value = getattr(ch, "angle_min_rad", None)  # an unvalidated object may lack them
    hi_value = getattr(ch, "angle_max_rad", None)
    if lo_value is None and hi_value is None:
        return []
    what = f"channel {ch.channel} joint-angle window"
    if lo_value is None or hi_value is None:
        return [
            f"{what} has a {'maximum' if lo_value is None else 'minimum'} but no "
            f"{'minimum' if lo_value is None else 'maximum'}: give both, or neither (the "
            "limits' own window then applies)"
        ]
    errors: list[str] = []
    lo = _number(f"{what} minimum", lo_value, errors)
    hi = _number(f"{what} maximum", hi_value, errors)
    for name, value in (("minimum", lo), ("maximum", hi)):
        if value is not None and not -ANGLE_BOUND_RAD <= value <= ANGLE_BOUND_RAD:
            errors.append(
                f"{what} {name} {_deg(value)} is beyond half a turn "
                f"(+-{math.degrees(ANGLE_BOUND_RAD):.0f}°)"
            )
    if lo is not None and hi is not None and not lo < hi:
        errors.append(f"{what} minimum {_deg(lo)} must be below its maximum {_deg(hi)}")
    return errors


def channel_joint_errors(ch: ChannelLimit) -> list[str]:
    """The problem of one channel's joint name (none when it names none): a joint of
    JOINT_NAMES."""
    joint = getattr(ch, "joint", None)  # an unvalidated object may lack it
    if joint is None or joint in JOINT_NAMES:
        return []
    return [
        f"channel {ch.channel} names the joint {joint!r}: a channel's joint is "
        f"{', '.join(JOINT_NAMES[:-1])} or {JOINT_NAMES[-1]} (or none)"
    ]


def limit_problems(limits: SafetyLimits) -> list[LimitProblem]:
    """`limits_errors`, each with the field that fixes it and its allowed range. Works on an
    unvalidated object too (see `fesapp.store.limit_check.unchecked_limits`)."""
    problems: list[LimitProblem] = []

    def check(field: str | None, messages: list[str]) -> None:
        allowed = allowed_range(field) if field else "one entry per channel 1-8"
        problems.extend(LimitProblem(field, m, allowed) for m in messages)

    def number(field: str, name: str, value: object) -> float | None:
        errors: list[str] = []
        value = _number(name, value, errors)
        check(field, errors)
        return value

    if not limits.channels:
        check(None, ["limits need at least one channel"])
    seen: set[int] = set()
    named: dict[str, int] = {}  # joint -> the first channel naming it
    for ch in limits.channels:
        if isinstance(ch.channel, bool) or not isinstance(ch.channel, int):
            check(None, [f"channel must be an integer 1-8, got {ch.channel!r}"])
            continue
        if ch.channel not in DEVICE_CHANNELS:
            check(None, [f"channel {ch.channel} does not exist; the stimulator has 1-8"])
        if ch.channel in seen:
            check(None, [f"channel {ch.channel} is listed twice"])
        seen.add(ch.channel)
        current_field = f"channel[{ch.channel}].max_current_ma"
        width_field = f"channel[{ch.channel}].max_pulse_width_us"
        current = number(current_field, f"channel {ch.channel} max current", ch.max_current_ma)
        if current is not None and not 0 <= current <= DEVICE_MAX_CURRENT_MA:
            check(current_field, [
                f"channel {ch.channel} max current {current:g} mA is outside the device range "
                f"0-{DEVICE_MAX_CURRENT_MA:g} mA"
            ])  # fmt: skip
            current = None
        width = number(width_field, f"channel {ch.channel} max pulse width", ch.max_pulse_width_us)
        if width is not None and not (
            width == 0 or DEVICE_MIN_PULSE_WIDTH_US <= width <= DEVICE_MAX_PULSE_WIDTH_US
        ):
            check(width_field, [
                f"channel {ch.channel} max pulse width {width:g} us is outside the device range "
                f"(0, or {DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us)"
            ])  # fmt: skip
            width = None
        if current is not None and width is not None and (width > 0) != (current > 0):
            # the zero one is what is missing: a current without a pulse width, or the reverse
            check(width_field if width == 0 else current_field, [
                f"channel {ch.channel}: a current of {current:g} mA with a pulse width of "
                f"{width:g} us cannot stimulate: set both to 0 (channel off) or a current of at "
                f"least {MIN_CURRENT_MA:g} mA and a pulse width of "
                f"{DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us"
            ])  # fmt: skip
        elif current is not None and 0 < current < MIN_CURRENT_MA:
            check(current_field, [
                f"channel {ch.channel} max current {current:g} mA is below "
                f"{MIN_CURRENT_MA:g} mA (0 switches the channel off)"
            ])  # fmt: skip
        check(f"channel[{ch.channel}].angle_window", channel_window_errors(ch))
        joint_field = f"channel[{ch.channel}].joint"
        joint_errors = channel_joint_errors(ch)
        check(joint_field, joint_errors)
        joint = getattr(ch, "joint", None)
        if joint is not None and not joint_errors:
            if joint in named:
                check(joint_field, [
                    f"channel {ch.channel} names the {joint}, as channel {named[joint]} does: "
                    f"a joint is moved by one channel, so name the {joint} on one of them only"
                ])  # fmt: skip
            else:
                named[joint] = ch.channel
    freq = number("max_frequency_hz", "max stimulation frequency", limits.max_frequency_hz)
    if freq is not None and not DEVICE_MIN_FREQUENCY_HZ <= freq <= DEVICE_MAX_FREQUENCY_HZ:
        check("max_frequency_hz", [
            f"max stimulation frequency {freq:g} Hz is outside the device range "
            f"{DEVICE_MIN_FREQUENCY_HZ:g}-{DEVICE_MAX_FREQUENCY_HZ:g} Hz"
        ])  # fmt: skip
    step = number(
        "max_pulse_width_step_us",
        "max pulse-width change per sample",
        limits.max_pulse_width_step_us,
    )
    # The first step from rest (0 us) is a pulse of `step` us: below 20 us the device refuses it.
    if step is not None and not DEVICE_MIN_PULSE_WIDTH_US <= step <= DEVICE_MAX_PULSE_WIDTH_US:
        check("max_pulse_width_step_us", [
            f"max pulse-width change per sample {step:g} us must be "
            f"{DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us (the first step "
            f"from 0 is a pulse of that width; the device cannot deliver less than "
            f"{DEVICE_MIN_PULSE_WIDTH_US:g} us)"
        ])  # fmt: skip
    lo = number("angle_min_rad", "joint-angle window minimum", limits.angle_min_rad)
    hi = number("angle_max_rad", "joint-angle window maximum", limits.angle_max_rad)
    if lo is not None and hi is not None and not lo < hi:
        check("angle_max_rad", [
            f"joint-angle window minimum {lo:g} rad must be below its maximum {hi:g}"
        ])  # fmt: skip
    for name, value in (("minimum", lo), ("maximum", hi)):
        if value is not None and not -ANGLE_BOUND_RAD <= value <= ANGLE_BOUND_RAD:
            check(f"angle_{name[:3]}_rad", [
                f"joint-angle window {name} {value:g} rad ({math.degrees(value):.0f} deg) is "
                f"beyond half a turn (+-{ANGLE_BOUND_RAD:.3f} rad, 180 deg)"
            ])  # fmt: skip
    trial = number("max_trial_s", "max trial length", limits.max_trial_s)
    session = number("max_session_s", "max session length", limits.max_session_s)
    if trial is not None and not 0 < trial <= MAX_TRIAL_S:
        check("max_trial_s", [
            f"max trial length must be positive and at most {MAX_TRIAL_S:g} s, got {trial:g} s"
        ])  # fmt: skip
    if session is not None and not session <= MAX_SESSION_S:
        check("max_session_s", [
            f"max session length {session:g} s is above {MAX_SESSION_S:g} s "
            f"({MAX_SESSION_S / 3600:g} h)"
        ])  # fmt: skip
    if trial is not None and session is not None and not session >= trial:
        check("max_session_s", [
            f"max session length {session:g} s must be at least the max trial length {trial:g} s"
        ])  # fmt: skip
    return problems
