"""Form text -> validated values, with one clear message per bad field (no Textual here).

The screens hand in the raw text of their inputs; everything a clinician can type wrong is
caught here and named, so the same checks are unit-tested without a terminal. Angles are typed
and shown in degrees, converted to the stored radians here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from fesapp.scenarios import builtin
from fesapp.session.setup import MODES, SessionConfig
from fesapp.store import ChannelLimit, LimitsError, SafetyLimits
from fesapp.store.limits import JOINT_NAMES

LIMIT_FIELDS: tuple[tuple[str, str], ...] = (
    ("max_frequency_hz", "Max stimulation frequency [Hz]"),
    ("max_pulse_width_step_us", "Max pulse-width change per sample [us]"),
    ("angle_min_deg", "Joint-angle window minimum [°]"),
    ("angle_max_deg", "Joint-angle window maximum [°]"),
    ("max_trial_s", "Max trial length [s]"),
    ("max_session_s", "Max session length [s]"),
)
CHANNEL_FIELDS: tuple[tuple[str, str], ...] = (
    ("max_current_ma", "max current [mA]"),
    ("max_pulse_width_us", "max pulse width [us]"),
)
# A channel's own joint-angle window (optional: both empty, the patient's window applies)
CHANNEL_WINDOW_FIELDS: tuple[tuple[str, str], ...] = (
    ("angle_min_deg", "joint-angle window minimum [°]"),
    ("angle_max_deg", "joint-angle window maximum [°]"),
)
# The joint a channel's muscle moves (optional: empty, none; a session then puts the joint at
# the channel's place in its Joints on it)
CHANNEL_JOINT_FIELDS: tuple[tuple[str, str], ...] = (("joint", "joint (its window's)"),)
JOINT_PLACEHOLDER = f"{', '.join(JOINT_NAMES)}, or empty (none)"
DEG_FIELDS = {"angle_min_deg": "angle_min_rad", "angle_max_deg": "angle_max_rad"}
MIN_TARGET_DEG = 5.0  # a smaller movement is no exercise (and 0 is no movement at all)
MAX_BANK_SIZE = 5000  # a bigger bank makes the between-trial update too slow for a session


class FormError(ValueError):
    """A value the clinician typed that cannot be used; `field` names the input."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def number(field: str, label: str, text: str) -> float:
    """A finite number from `text`, or FormError naming `label`."""
    if not text.strip():  # a new patient's limits form starts empty
        raise FormError(field, f"{label}: give a number")
    try:
        value = float(text.strip())
    except ValueError:
        raise FormError(field, f"{label}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise FormError(field, f"{label} must be a finite number")
    return value


def number_list(field: str, label: str, text: str) -> list[float]:
    """Comma- or space-separated numbers, at least one, no repeats."""
    parts = [p for p in text.replace(",", " ").split() if p]
    if not parts:
        raise FormError(field, f"{label}: give at least one value")
    values = [number(field, label, p) for p in parts]
    if len(set(values)) != len(values):
        raise FormError(field, f"{label}: a value is repeated")
    return values


def channel_key(channel: int, name: str) -> str:
    return f"ch{channel}.{name}"


def _deg_text(value: float | None) -> str:
    return "" if value is None else f"{math.degrees(value):.4g}"


def limits_form_values(limits: SafetyLimits | None) -> dict[str, str]:
    """The editor's initial text for `limits` (empty fields and channel 1 when none yet; a
    channel's window empty when it has none)."""
    values: dict[str, str] = {}
    channels = limits.channels if limits is not None else (None,)
    for ch in channels:
        number_ = 1 if ch is None else ch.channel
        for name, _ in CHANNEL_FIELDS:
            values[channel_key(number_, name)] = "" if ch is None else f"{getattr(ch, name):g}"
        for name, _ in CHANNEL_WINDOW_FIELDS:
            value = None if ch is None else getattr(ch, DEG_FIELDS[name])
            values[channel_key(number_, name)] = _deg_text(value)
        values[channel_key(number_, "joint")] = (ch.joint if ch is not None else None) or ""
    for name, _ in LIMIT_FIELDS:
        if limits is None:
            values[name] = ""
        elif name in DEG_FIELDS:
            values[name] = f"{math.degrees(getattr(limits, DEG_FIELDS[name])):.4g}"
        else:
            values[name] = f"{getattr(limits, name):g}"
    return values


def _scalar(name: str, value: float) -> tuple[str, float]:
    """A form field's value as the SafetyLimits field (degrees -> radians)."""
    if name in DEG_FIELDS:
        return DEG_FIELDS[name], math.radians(value)
    return name, value


def limits_problems(
    values: Mapping[str, str], channels: tuple[int, ...], baseline: SafetyLimits
) -> list[FormError]:
    """Every bad field of the editor at once (the store's validation names only the first).

    Each typed value is checked alone against `baseline` (a valid set: the current limits), so
    every field gets its own message; a cross-field problem left over is reported last."""
    problems: list[FormError] = []
    parsed: dict[str, float] = {}
    labels = {channel_key(ch, n): f"channel {ch} {label}" for ch in channels
              for n, label in CHANNEL_FIELDS + CHANNEL_WINDOW_FIELDS + CHANNEL_JOINT_FIELDS
              }  # fmt: skip
    labels |= dict(LIMIT_FIELDS)
    windows: dict[int, tuple[float, float] | None] = {}
    for ch in channels:  # optional, both ends or neither: checked as a pair
        try:
            windows[ch] = channel_window(values, ch)
        except FormError as exc:
            problems.append(exc)
    named: dict[str, int] = {}
    for ch in channels:  # optional; a known joint, each on one channel only
        try:
            joint = channel_joint(values, ch)
        except FormError as exc:
            problems.append(exc)
            continue
        if joint is not None and joint in named:
            problems.append(FormError(channel_key(ch, "joint"), (
                f"Channel {ch} names the {joint}, as channel {named[joint]} does: a joint is "
                f"moved by one channel, so name the {joint} on one of them only")))  # fmt: skip
        elif joint is not None:
            named[joint] = ch
    for key, label in labels.items():
        if key.startswith("ch") and (key.endswith("_deg") or key.endswith(".joint")):
            continue
        try:
            parsed[key] = number(key, label.split(" [")[0], values[key])
        except FormError as exc:
            problems.append(exc)
    lo, hi = parsed.get("angle_min_deg"), parsed.get("angle_max_deg")
    if lo is not None and hi is not None and not lo < hi:
        problems.append(
            FormError(
                "angle_min_deg",
                f"Joint-angle window minimum {lo:g}° must be below its maximum {hi:g}°",
            )
        )
        parsed.pop("angle_min_deg")
    for key, value in parsed.items():
        try:
            _with(baseline, key, value)
        except LimitsError as exc:
            problems.append(FormError(key, str(exc)))
    for ch, window in windows.items():
        if window is None:
            continue
        try:
            _with_window(baseline, ch, window)
        except LimitsError as exc:
            for error in exc.errors:
                end = "angle_max_deg" if " window maximum " in error else "angle_min_deg"
                problems.append(FormError(channel_key(ch, end), error))
    if not problems:
        try:
            limits_from_form(values, channels, baseline)
        except (FormError, LimitsError) as exc:
            problems.append(FormError(getattr(exc, "field", "") or "", str(exc)))
    order = list(labels)  # in the editor's order, so the first one named is the first field
    return sorted(problems, key=lambda p: order.index(p.field) if p.field in order else len(order))


def _with(baseline: SafetyLimits, key: str, value: float) -> SafetyLimits:
    """`baseline` with one form field changed (validated as a whole on construction)."""
    from dataclasses import replace

    if key.startswith("ch"):
        ch_text, name = key[2:].split(".", 1)
        ch = int(ch_text)
        chans = [c for c in baseline.channels if c.channel != ch]
        old = next((c for c in baseline.channels if c.channel == ch), baseline.channels[0])
        chans.append(replace(old, channel=ch, **{name: value}))
        return replace(baseline, channels=tuple(chans))
    field, converted = _scalar(key, value)
    return replace(baseline, **{field: converted})


def _with_window(baseline: SafetyLimits, ch: int, window: tuple[float, float]) -> SafetyLimits:
    """`baseline` with channel `ch`'s window set (degrees), validated on construction."""
    from dataclasses import replace

    old = next((c for c in baseline.channels if c.channel == ch), baseline.channels[0])
    new = replace(old, channel=ch, angle_min_rad=math.radians(window[0]),
                  angle_max_rad=math.radians(window[1]))  # fmt: skip
    return replace(baseline, channels=(*(c for c in baseline.channels if c.channel != ch), new))


def channel_window(values: Mapping[str, str], ch: int) -> tuple[float, float] | None:
    """Channel `ch`'s own joint-angle window as typed [deg]: None when both ends are empty
    (the patient's window applies), FormError for one end only, a non-number or min >= max."""
    lo_key, hi_key = (channel_key(ch, n) for n, _ in CHANNEL_WINDOW_FIELDS)
    lo_text, hi_text = values.get(lo_key, "").strip(), values.get(hi_key, "").strip()
    if not lo_text and not hi_text:
        return None
    what = f"channel {ch} joint-angle window"
    if not lo_text or not hi_text:
        missing, given = ("minimum", "maximum") if not lo_text else ("maximum", "minimum")
        raise FormError(
            lo_key if not lo_text else hi_key,
            f"{what}: a {given} without a {missing}: give both, or leave both empty (the "
            "patient's window then applies)",
        )
    lo = number(lo_key, f"{what} minimum", lo_text)
    hi = number(hi_key, f"{what} maximum", hi_text)
    if not lo < hi:
        raise FormError(lo_key, f"{what} minimum {lo:g}° must be below its maximum {hi:g}°")
    return lo, hi


def channel_joint(values: Mapping[str, str], ch: int) -> str | None:
    """Channel `ch`'s joint as typed: None when empty (or "none"), FormError for a name that is
    not a joint."""
    key = channel_key(ch, "joint")
    text = values.get(key, "").strip().lower()
    if text in ("", "none"):
        return None
    if text not in JOINT_NAMES:
        raise FormError(
            key,
            f"Channel {ch} joint: {text!r} is not a joint: give {', '.join(JOINT_NAMES)}, or "
            "leave it empty (none)",
        )
    return text


def limits_from_form(
    values: Mapping[str, str], channels: tuple[int, ...], baseline: SafetyLimits | None = None
) -> SafetyLimits:
    """SafetyLimits from the editor's text; FormError for text, LimitsError (from the store's
    own validation against the device limits) for values out of range. An angle left as shown
    for `baseline` keeps its exact stored radians (the degrees shown are rounded)."""
    chans = []
    for ch in channels:
        current = number(
            channel_key(ch, "max_current_ma"),
            f"channel {ch} max current",
            values[channel_key(ch, "max_current_ma")],
        )
        width = number(
            channel_key(ch, "max_pulse_width_us"),
            f"channel {ch} max pulse width",
            values[channel_key(ch, "max_pulse_width_us")],
        )
        window = channel_window(values, ch)
        lo = hi = None
        if window is not None:
            lo, hi = math.radians(window[0]), math.radians(window[1])
            kept = _kept_window(values, ch, baseline)
            if kept is not None:  # as shown for the stored limits: their exact radians
                lo, hi = kept
        chans.append(ChannelLimit(ch, current, width, lo, hi, channel_joint(values, ch)))
    scalars = dict(_scalar(name, number(name, label, values[name])) for name, label in LIMIT_FIELDS)
    lo, hi = (number(n, n, values[n]) for n in DEG_FIELDS)
    if not lo < hi:
        raise FormError(
            "angle_min_deg",
            f"Joint-angle window minimum {lo:g}° must be below its maximum {hi:g}°",
        )
    if baseline is not None:
        shown = limits_form_values(baseline)
        for name, field in DEG_FIELDS.items():
            if values[name].strip() == shown[name]:
                scalars[field] = getattr(baseline, field)
    return SafetyLimits(channels=tuple(chans), **scalars)


def _kept_window(
    values: Mapping[str, str], ch: int, baseline: SafetyLimits | None
) -> tuple[float, float] | None:
    """Channel `ch`'s stored window when both ends are left as shown for `baseline`."""
    if baseline is None:
        return None
    old = next((c for c in baseline.channels if c.channel == ch), None)
    if old is None or old.angle_min_rad is None or old.angle_max_rad is None:
        return None
    shown = (_deg_text(old.angle_min_rad), _deg_text(old.angle_max_rad))
    typed = tuple(values[channel_key(ch, n)].strip() for n, _ in CHANNEL_WINDOW_FIELDS)
    return (old.angle_min_rad, old.angle_max_rad) if typed == shown else None


@dataclass(frozen=True)
class SessionForm:
    """The new-session screen's text inputs (defaults: the paper's task and preset)."""

    target_deg: str = "114.6"  # the paper's 2.0 rad
    durations_s: str = "2.2 2.6 3.0 3.4 3.8"
    bank: str = "paper"  # "paper" | "custom"
    zeta: str = "0.4 0.7 1.0 1.3 1.6"
    omega: str = "2 5 8 11"
    k: str = "0.1 0.2 0.3 0.4 0.5 0.6 0.7 0.8"
    Q: str = "10"
    dwell: str = ""
    mode: str = "clinical"
    current_mA: str = "30"
    channel: str = "1"
    hardware: str = "mock"  # "mock" | "serial" | "bench" (serial stimulator, virtual arm)
    device: str = "rehastim2"  # the stimulator: "rehastim2" | "p24"
    serial_url: str = ""
    can_interface: str = "socketcan"
    can_channel: str = "can0"
    saved_rig: str = ""  # a saved rig's name (`fesapp rig add`): its settings replace the above
    # a multi-joint reach (issue 25), e.g. "shoulder,elbow,wrist": each joint on the channel the
    # patient's limits name for it (else its place: joint j on channel j + 1), the
    # joints' own targets and banks (fesapp.session.joints); empty: the elbow session above
    joints: str = ""


def with_saved_rig(form: SessionForm) -> tuple[SessionForm, dict[str, object]]:
    """The form with the saved rig's ports and device (FormError if it cannot be read), and
    the SessionConfig values only a saved rig sets (none without one)."""
    if not form.saved_rig:
        return form, {}
    from dataclasses import replace

    from fesapp.session.rigs.saved import RigFileError, get_rig

    try:
        rig = get_rig(form.saved_rig)
    except RigFileError as exc:
        raise FormError("saved_rig", str(exc)) from None
    form = replace(
        form,
        hardware="serial" if rig.real_encoder else "bench",
        device=rig.device,
        serial_url=rig.stimulator,
        can_interface=rig.can_interface or "",
        can_channel=rig.can_channel or "",
    )
    return form, {
        "node_id": rig.node_id,
        "sensor_stale_s": rig.sensor_stale_ms / 1e3,
        "saved_rig": {"name": rig.name, "file": rig.source, "settings": rig.settings()},
    }


def paper_grid() -> dict[str, list[float]]:
    return {k: list(v) for k, v in builtin("paper").grid.items()}


def grid_from_form(form: SessionForm, N: int = 400, Ts: float = 0.01) -> dict[str, list[float]]:
    """The candidate grid: the paper's zeta/omega/k (or the custom lists) and T from the
    movement durations, converted from seconds to samples."""
    seconds = number_list("durations_s", "Movement durations", form.durations_s)
    T = []
    for s in seconds:
        samples = round(s / Ts)
        if not 1 <= samples <= N:
            raise FormError(
                "durations_s",
                f"Movement duration {s:g} s is outside the trial (0-{N * Ts:g} s)",
            )
        T.append(samples)
    if len(set(T)) != len(T):
        raise FormError("durations_s", "Movement durations repeat after rounding to samples")
    if form.bank == "paper":
        grid = paper_grid()
    elif form.bank == "custom":
        grid = {
            "zeta": number_list("zeta", "Damping ζ", form.zeta),
            "omega": number_list("omega", "Natural frequency ω", form.omega),
            "k": number_list("k", "CNS gain k", form.k),
        }
        for key, label in (("zeta", "Damping ζ"), ("omega", "Natural frequency ω")):
            if min(grid[key]) <= 0:
                raise FormError(key, f"{label} values must be above 0")
        if min(grid["k"]) < 0:
            raise FormError("k", "CNS gain k values must not be negative")
    else:
        raise FormError("bank", f"unknown bank {form.bank!r}: paper or custom")
    grid["T"] = [float(t) for t in T]
    size = math.prod(len(v) for v in grid.values())
    if size > MAX_BANK_SIZE:
        raise FormError(
            "bank", f"The bank has {size} candidate models; at most {MAX_BANK_SIZE} are allowed"
        )
    return grid


def session_config_from_form(
    form: SessionForm,
    limits: SafetyLimits | None,
    *,
    realtime: bool = False,
) -> SessionConfig:
    """A SessionConfig the patient's limits allow, or FormError naming the first bad input."""
    form, from_saved_rig = with_saved_rig(form)
    if limits is None:
        raise FormError("limits", "This patient has no safety limits yet: an admin must set them")
    target_deg = number("target_deg", "Target angle", form.target_deg)
    if not form.joints.strip():  # several joints: each its own target, checked in its window
        # the window of the session's channel: its own, else the patient's (a channel the
        # limits lack is named below)
        text = form.channel.strip()
        channel_no = int(text) if text.isdigit() else None
        window = limits.angle_window(channel_no)
        lo, hi = math.degrees(window[0]), math.degrees(window[1])
        on = f" on channel {channel_no}" if window != limits.angle_window() else ""
        if not lo < target_deg < hi:
            raise FormError(
                "target_deg",
                f"Target angle {target_deg:g}° is outside the patient's joint-angle window "
                f"{lo:.0f}°..{hi:.0f}°{on}",
            )
    if target_deg < MIN_TARGET_DEG:
        raise FormError(
            "target_deg",
            f"Target angle {target_deg:g}° is too small: the movement must be at least "
            f"{MIN_TARGET_DEG:g}°",
        )
    target = math.radians(target_deg)
    grid = grid_from_form(form)
    Q = number("Q", "Q", form.Q)
    if Q <= 0:
        raise FormError("Q", "Q must be above 0")
    dwell: int | None = None
    if form.dwell.strip():
        d = number("dwell", "Dwell", form.dwell)
        if not d.is_integer() or d < 1:
            raise FormError("dwell", "Dwell must be a whole number of trials, at least 1")
        dwell = int(d)
    if form.mode not in MODES:
        raise FormError("mode", f"Mode must be one of {', '.join(sorted(MODES))}")
    channel_f = number("channel", "Channel", form.channel)
    if not channel_f.is_integer():
        raise FormError("channel", "Channel must be a whole number 1-8")
    channel = int(channel_f)
    try:
        ch_limit = limits.channel(channel)
    except KeyError:
        allowed = ", ".join(str(c.channel) for c in limits.channels)
        raise FormError(
            "channel", f"Channel {channel} may not stimulate this patient (allowed: {allowed})"
        ) from None
    current = number("current_mA", "Current", form.current_mA)
    if not current.is_integer() or not 0 < current <= ch_limit.max_current_ma:
        raise FormError(
            "current_mA",
            f"Current must be a whole number of mA above 0 and at most the patient's limit "
            f"{ch_limit.max_current_ma:g} mA on channel {channel}",
        )
    from fesapp.session.rigs.devices import DEVICES, DeviceRangeError

    if form.device not in DEVICES:
        raise FormError("device", f"Stimulator must be one of {', '.join(DEVICES)}")
    frequency = min(25.0, limits.max_frequency_hz)
    try:
        DEVICES[form.device].check(
            limits, channel=channel, current_mA=current, frequency_hz=frequency
        )
    except DeviceRangeError as exc:
        raise FormError("device", f"{str(exc)[0].upper()}{str(exc)[1:]}") from None
    hardware: dict[str, object]
    if form.hardware == "mock":
        hardware = {"hardware": "mock", "realtime": realtime}
    elif form.hardware == "serial":
        if not form.serial_url.strip():
            raise FormError("serial_url", "Give the stimulator's serial port, e.g. /dev/ttyUSB0")
        if not form.can_channel.strip():
            raise FormError("can_channel", "Give the encoder's CAN channel, e.g. can0")
        hardware = {
            "hardware": "serial",
            "serial_url": form.serial_url.strip(),
            "can_interface": form.can_interface.strip() or "socketcan",
            "can_channel": form.can_channel.strip(),
        }
    elif form.hardware == "bench":  # a real stimulator on a resistor load, the virtual arm
        if not form.serial_url.strip():
            raise FormError("serial_url", "Give the stimulator's serial port, e.g. /dev/ttyUSB0")
        hardware = {"hardware": "bench", "serial_url": form.serial_url.strip(), "realtime": True}
    else:
        raise FormError("hardware", "Hardware must be mock, serial or bench")
    joints: tuple[str, ...] = ()
    if form.joints.strip():
        from fesapp.session.joints import JointChannelError, joint_specs, parse_joints

        if form.hardware != "mock":
            raise FormError("joints", "Several joints run on the mock rig only for now")
        try:
            joints = parse_joints(form.joints)
        except ValueError as exc:
            raise FormError("joints", f"{str(exc)[0].upper()}{str(exc)[1:]}") from None
        try:  # each joint on the channel the patient's limits name for it, else its place
            specs = joint_specs(joints, limits=limits)
        except JointChannelError as exc:
            raise FormError("joints", f"{str(exc)[0].upper()}{str(exc)[1:]}") from None
        for spec in specs:
            try:
                limit = limits.channel(spec.channel)
            except KeyError:
                raise FormError(
                    "joints",
                    f"Channel {spec.channel} (the {spec.joint}'s {spec.muscle}) may not "
                    "stimulate this patient: an admin sets its limits first",
                ) from None
            if current > limit.max_current_ma:
                raise FormError(
                    "current_mA",
                    f"Current {current:g} mA is above the patient's limit "
                    f"{limit.max_current_ma:g} mA on channel {spec.channel}",
                )
    return SessionConfig(
        joints=joints,
        target_rad=target,
        grid=grid,
        Q=Q,
        mode=form.mode,
        dwell=dwell,
        current_mA=int(current),
        frequency_hz=frequency,
        channel=channel,
        device=form.device,
        **hardware,  # type: ignore[arg-type]
        **from_saved_rig,  # type: ignore[arg-type]
    )


__all__ = [
    "CHANNEL_FIELDS",
    "CHANNEL_JOINT_FIELDS",
    "CHANNEL_WINDOW_FIELDS",
    "JOINT_PLACEHOLDER",
    "LIMIT_FIELDS",
    "FormError",
    "LimitsError",
    "SessionForm",
    "channel_window",
    "grid_from_form",
    "limits_form_values",
    "limits_from_form",
    "limits_problems",
    "number",
    "number_list",
    "session_config_from_form",
    "with_saved_rig",
]
