"""ScienceMode2 command numbers, result codes, device limits and parameter validation (pure).

Project choices where hardware.md leaves room (tested):
- Pulse width: 0 or 20-500 us. 1-19 us is REJECTED, not sent: the firmware would silently
  raise it to 20 us, so the delivered value would differ from the one requested and recorded.
  The device side (an emulator) reads such payloads as the firmware does: `as_device_reads`.
- Current: 0-130 mA in 1 mA steps (the protocol text). The vendor README's 0-126 mA in 2 mA
  steps is a property of the output stage that the session's per-patient limits must respect.
- Main time: code 0-2048, t1 = code * 0.5 + 1 ms; code 0 is one-shot, any other code must give
  t1 >= 8 ms (code >= 14, the firmware minimum). Group time: t2 = code * 0.5 + 1.5 ms >= 8 ms
  (code 13-255). Frequencies 1-50 Hz map to a main time code by rounding to the 0.5 ms grid;
  `frequency_for_main_time_code` gives the frequency actually delivered.
- Channels are 1-8 everywhere in this API.
"""

from __future__ import annotations

from enum import IntEnum


class Command(IntEnum):
    INIT = 1
    INIT_ACK = 2
    UNKNOWN_COMMAND = 3
    WATCHDOG = 4
    GET_STIMULATION_MODE = 10
    GET_STIMULATION_MODE_ACK = 11
    INIT_CHANNEL_LIST_MODE = 30
    INIT_CHANNEL_LIST_MODE_ACK = 31
    START_CHANNEL_LIST_MODE = 32
    START_CHANNEL_LIST_MODE_ACK = 33
    STOP_CHANNEL_LIST_MODE = 34
    STOP_CHANNEL_LIST_MODE_ACK = 35
    SINGLE_PULSE = 36
    SINGLE_PULSE_ACK = 37
    STIMULATION_ERROR = 38


class Result(IntEnum):
    """Ack results (signed int8)."""

    OK = 0
    TRANSFER_ERROR = -1
    PARAMETER_ERROR = -2
    WRONG_MODE = -3
    INCOMPATIBLE_VERSION = -5
    BUSY = -8


class StimulationMode(IntEnum):
    START = 0
    INITIALISED = 1
    STARTED = 2


# Figure 4 (section 3.6; docs/spec/vendor/README.md): the stimulation mode after a command
# the device accepts in a mode; a pair not listed is refused with -3 (wrong mode). Stop leads
# from every mode back to start mode, so a new trial needs InitChannelListMode again.
FIGURE_4: dict[tuple[int, int], int] = {
    (StimulationMode.START, Command.INIT_CHANNEL_LIST_MODE): StimulationMode.INITIALISED,
    (StimulationMode.INITIALISED, Command.START_CHANNEL_LIST_MODE): StimulationMode.STARTED,
    (StimulationMode.STARTED, Command.START_CHANNEL_LIST_MODE): StimulationMode.STARTED,
    (StimulationMode.START, Command.SINGLE_PULSE): StimulationMode.START,
    **{(m, Command.STOP_CHANNEL_LIST_MODE): StimulationMode.START for m in StimulationMode},
    **{(m, Command.GET_STIMULATION_MODE): m for m in StimulationMode},
}


def next_stimulation_mode(mode: int, command: int) -> int | None:
    """Figure 4: the mode after `command` in `mode`, or None if the device refuses it (-3)."""
    return FIGURE_4.get((mode, command))


class ErrorCode(IntEnum):
    """StimulationError codes (signed int8)."""

    EMERGENCY_SWITCH = -1
    ELECTRODE = -2
    STIMULATION_MODULE = -3


PULSE_WIDTH_MAX_US = 500
PULSE_WIDTH_MIN_US = 20  # 0 is allowed too (no pulse)
CURRENT_MAX_MA = 130
CHANNELS = range(1, 9)
MAIN_TIME_CODE_MAX = 2048
MAIN_TIME_CODE_MIN = 14  # t1 = 8 ms, the firmware minimum (0 = one-shot is also allowed)
GROUP_TIME_CODE_MIN = 13  # t2 = 8 ms
FREQUENCY_MIN_HZ = 1.0
FREQUENCY_MAX_HZ = 50.0
PULSE_MODES = {0: "single", 1: "doublet", 2: "triplet"}


class ProtocolError(ValueError):
    """Base of every codec error."""


class ParameterError(ProtocolError):
    """A value outside what the protocol/device allows; `parameter` names it."""

    def __init__(self, parameter: str, value: object, allowed: str) -> None:
        super().__init__(f"{parameter} = {value!r} is not allowed: {allowed}")
        self.parameter = parameter
        self.value = value


class MalformedPayload(ProtocolError):
    """A payload that does not fit its command (length or field values)."""

    def __init__(self, command: int, payload: bytes, reason: str) -> None:
        super().__init__(f"command {command}: malformed payload {payload.hex(' ')!r}: {reason}")
        self.command = command
        self.payload = payload


class UnsupportedCommand(ProtocolError):
    def __init__(self, command: int) -> None:
        super().__init__(f"command {command} is not a ScienceMode2 command this codec knows")
        self.command = command


def check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ParameterError(name, value, f"an integer in {lo}..{hi}")
    return value


def check_pulse_width(value: object, name: str = "pulse_width_us") -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(name, value, "an integer number of microseconds")
    if value != 0 and not PULSE_WIDTH_MIN_US <= value <= PULSE_WIDTH_MAX_US:
        raise ParameterError(
            name, value, "0 or 20..500 us (1..19 would be raised to 20 by the firmware)"
        )
    return value


def check_current(value: object, name: str = "current_mA") -> int:
    return check_int(name, value, 0, CURRENT_MAX_MA)


def check_channels(channels: object, name: str = "channels") -> tuple[int, ...]:
    try:
        items = tuple(channels)  # type: ignore[call-overload]
    except TypeError:
        raise ParameterError(name, channels, "a sequence of channel numbers 1..8") from None
    for ch in items:
        check_int(f"{name} entry", ch, 1, 8)
    if len(set(items)) != len(items):
        raise ParameterError(name, items, "each channel at most once")
    return tuple(sorted(items))


def main_time_ms(code: int) -> float:
    return code * 0.5 + 1.0


def group_time_ms(code: int) -> float:
    return code * 0.5 + 1.5


def check_main_time_code(code: object) -> int:
    check_int("main_time_code", code, 0, MAIN_TIME_CODE_MAX)
    if 0 < code < MAIN_TIME_CODE_MIN:  # type: ignore[operator]
        raise ParameterError(
            "main_time_code", code, "0 (one-shot) or 14..2048 (t1 >= 8 ms, firmware minimum)"
        )
    return code  # type: ignore[return-value]


def check_group_timing(main_time_code: int, group_time_code: int, modes: object) -> None:
    """Table 2: t1 >= nPgr * t2, nPgr = 1, 2 or 3 for the largest pulse group mode used
    (0 single, 1 doublet, 2 triplet). One-shot (code 0) has no t1 and nothing to check."""
    if main_time_code == 0:
        return
    n_pgr = 1 + max((int(m) for m in modes), default=0)  # type: ignore[attr-defined]
    t1, t2 = main_time_ms(main_time_code), group_time_ms(group_time_code)
    if t1 < n_pgr * t2:
        raise ParameterError(
            "pulse group mode",
            PULSE_MODES.get(n_pgr - 1, n_pgr - 1),
            f"t1 = {t1:g} ms must be >= {n_pgr} x t2 = {n_pgr * t2:g} ms (Table 2)",
        )


def check_frequency(frequency_hz: object) -> float:
    ok = isinstance(frequency_hz, int | float) and not isinstance(frequency_hz, bool)
    if not ok or not FREQUENCY_MIN_HZ <= frequency_hz <= FREQUENCY_MAX_HZ:  # type: ignore[operator]
        raise ParameterError("frequency_hz", frequency_hz, "a number in 1..50 Hz")
    return float(frequency_hz)  # type: ignore[arg-type]


def main_time_code_for_frequency(frequency_hz: float) -> int:
    """The main time code whose period is nearest to 1/frequency (0.5 ms grid)."""
    period_ms = 1000.0 / check_frequency(frequency_hz)
    return check_main_time_code(round((period_ms - 1.0) / 0.5))


def frequency_for_main_time_code(code: int) -> float:
    """The stimulation frequency [Hz] a main time code actually gives."""
    check_main_time_code(code)
    if code == 0:
        raise ParameterError("main_time_code", code, "a periodic code (0 is one-shot)")
    return 1000.0 / main_time_ms(code)


def as_device_reads(command: int, payload: bytes) -> bytes:
    """The payload as the RehaStim2 firmware takes it (vendor 4.3, StartChannelListMode and
    SinglePulse: "in current version [20, 500] us, if (pw < 20) then pw = 20"): pulse widths
    1-19 raised to 20. The PC side never sends them (check_pulse_width refuses them, so the
    delivered width is the one asked for); an emulator of the device must accept them."""
    if command == Command.SINGLE_PULSE and len(payload) == 4:
        offsets: range = range(1, 2)
    elif command == Command.START_CHANNEL_LIST_MODE and len(payload) % 4 == 0:
        offsets = range(1, len(payload), 4)
    else:
        return payload
    out = bytearray(payload)
    for i in offsets:
        if 0 < (out[i] << 8 | out[i + 1]) < PULSE_WIDTH_MIN_US:
            out[i : i + 2] = PULSE_WIDTH_MIN_US.to_bytes(2, "big")
    return bytes(out)


def result_meaning(result: int) -> str:
    try:
        return Result(result).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown result {result}"


def error_meaning(code: int) -> str:
    names = {
        -1: "emergency switch pressed or missing",
        -2: "electrode error",
        -3: "stimulation module error",
    }
    return names.get(code, f"unknown stimulation error {code}")
