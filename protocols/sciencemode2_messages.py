"""ScienceMode2 typed messages, payload layouts and parameter validation (pure).

Every message is a frozen dataclass with a `COMMAND` number, `to_payload()` and
`from_payload(payload)`. Values are validated when the message is built, so nothing invalid
can reach the encoder: a bad value raises `ParameterError` (a ValueError) naming the parameter.
`decode_message(frame)` turns a decoded frame into its message and raises `MalformedPayload`
for a payload that does not fit the command, `UnsupportedCommand` for a command it does not know.

Project choices where hardware.md leaves room (tested):
- Pulse width: 0 or 20-500 us. 1-19 us is REJECTED, not sent: the firmware would silently
  raise it to 20 us, so the delivered value would differ from the one requested and recorded.
- Current: 0-130 mA in 1 mA steps (the protocol text). The vendor README's 0-126 mA in 2 mA
  steps is a property of the output stage that the session's per-patient limits must respect.
- Main time: code 0-2048, t1 = code * 0.5 + 1 ms; code 0 is one-shot, any other code must give
  t1 >= 8 ms (code >= 14, the firmware minimum). Group time: t2 = code * 0.5 + 1.5 ms >= 8 ms
  (code 13-255). Frequencies 1-50 Hz map to a main time code by rounding to the 0.5 ms grid;
  `frequency_for_main_time_code` gives the frequency actually delivered.
- Channels are 1-8 everywhere in this API; SinglePulse sends channel - 1 (0-7) on the wire.
- 16-bit fields are MSB first (the tables and all drivers; the text's "little endian" is wrong).
- Payloads the description does not spell out: Init carries one byte (protocol version),
  UnknownCommand one byte (the command number it did not know), GetStimulationModeAck two
  bytes (result, mode).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, Protocol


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


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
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
    return _check_int(name, value, 0, CURRENT_MAX_MA)


def check_channels(channels: object, name: str = "channels") -> tuple[int, ...]:
    try:
        items = tuple(channels)  # type: ignore[call-overload]
    except TypeError:
        raise ParameterError(name, channels, "a sequence of channel numbers 1..8") from None
    for ch in items:
        _check_int(f"{name} entry", ch, 1, 8)
    if len(set(items)) != len(items):
        raise ParameterError(name, items, "each channel at most once")
    return tuple(sorted(items))


def main_time_ms(code: int) -> float:
    return code * 0.5 + 1.0


def group_time_ms(code: int) -> float:
    return code * 0.5 + 1.5


def check_main_time_code(code: object) -> int:
    _check_int("main_time_code", code, 0, MAIN_TIME_CODE_MAX)
    if 0 < code < MAIN_TIME_CODE_MIN:  # type: ignore[operator]
        raise ParameterError(
            "main_time_code", code, "0 (one-shot) or 14..2048 (t1 >= 8 ms, firmware minimum)"
        )
    return code  # type: ignore[return-value]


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


def _mask(channels: tuple[int, ...]) -> int:
    return sum(1 << (ch - 1) for ch in channels)


def _unmask(mask: int) -> tuple[int, ...]:
    return tuple(ch for ch in CHANNELS if mask & (1 << (ch - 1)))


def _int8(value: int) -> int:
    return value - 256 if value > 127 else value


class Message(Protocol):
    COMMAND: ClassVar[int]

    def to_payload(self) -> bytes: ...


def _expect_len(cls: type, payload: bytes, *lengths: int) -> None:
    if len(payload) not in lengths:
        want = " or ".join(str(n) for n in lengths)
        raise MalformedPayload(cls.COMMAND, payload, f"{len(payload)} bytes, expected {want}")  # type: ignore[attr-defined]


@dataclass(frozen=True)
class _Empty:
    COMMAND: ClassVar[int] = -1

    def to_payload(self) -> bytes:
        return b""

    @classmethod
    def from_payload(cls, payload: bytes) -> _Empty:
        _expect_len(cls, payload, 0)
        return cls()


@dataclass(frozen=True)
class _ResultAck:
    """An ack carrying one signed result byte (0 ok, negative = error, see Result)."""

    COMMAND: ClassVar[int] = -1
    result: int = 0

    def __post_init__(self) -> None:
        _check_int("result", self.result, -128, 127)

    @property
    def ok(self) -> bool:
        return self.result == Result.OK

    def to_payload(self) -> bytes:
        return bytes((self.result & 0xFF,))

    @classmethod
    def from_payload(cls, payload: bytes) -> _ResultAck:
        _expect_len(cls, payload, 1)
        return cls(_int8(payload[0]))


@dataclass(frozen=True)
class Init:
    """Device -> PC, repeated every 500 ms until acknowledged."""

    COMMAND: ClassVar[int] = Command.INIT
    version: int = 1

    def __post_init__(self) -> None:
        _check_int("version", self.version, 0, 255)

    def to_payload(self) -> bytes:
        return bytes((self.version,))

    @classmethod
    def from_payload(cls, payload: bytes) -> Init:
        _expect_len(cls, payload, 1)
        return cls(payload[0])


@dataclass(frozen=True)
class InitAck(_ResultAck):
    """PC -> device: 0 ok, -5 incompatible version."""

    COMMAND: ClassVar[int] = Command.INIT_ACK


@dataclass(frozen=True)
class UnknownCommand:
    """Device -> PC: the device did not know `command`."""

    COMMAND: ClassVar[int] = Command.UNKNOWN_COMMAND
    command: int = 0

    def __post_init__(self) -> None:
        _check_int("command", self.command, 0, 255)

    def to_payload(self) -> bytes:
        return bytes((self.command,))

    @classmethod
    def from_payload(cls, payload: bytes) -> UnknownCommand:
        _expect_len(cls, payload, 1)
        return cls(payload[0])


@dataclass(frozen=True)
class Watchdog(_Empty):
    COMMAND: ClassVar[int] = Command.WATCHDOG


@dataclass(frozen=True)
class GetStimulationMode(_Empty):
    COMMAND: ClassVar[int] = Command.GET_STIMULATION_MODE


@dataclass(frozen=True)
class GetStimulationModeAck:
    COMMAND: ClassVar[int] = Command.GET_STIMULATION_MODE_ACK
    result: int = 0
    mode: int = StimulationMode.START

    def __post_init__(self) -> None:
        _check_int("result", self.result, -128, 127)
        _check_int("mode", self.mode, 0, 2)

    @property
    def ok(self) -> bool:
        return self.result == Result.OK

    def to_payload(self) -> bytes:
        return bytes((self.result & 0xFF, self.mode))

    @classmethod
    def from_payload(cls, payload: bytes) -> GetStimulationModeAck:
        _expect_len(cls, payload, 2)
        return cls(_int8(payload[0]), payload[1])


@dataclass(frozen=True)
class InitChannelListMode:
    """Prepare channel list mode. `channels` are 1-based; t1 from main_time_code."""

    COMMAND: ClassVar[int] = Command.INIT_CHANNEL_LIST_MODE
    channels: tuple[int, ...]
    main_time_code: int
    low_frequency_factor: int = 0
    low_frequency_channels: tuple[int, ...] = ()
    group_time_code: int = GROUP_TIME_CODE_MIN
    channel_execution: int = 0

    def __post_init__(self) -> None:
        channels = check_channels(self.channels)
        if not channels:
            raise ParameterError("channels", self.channels, "at least one channel")
        low = check_channels(self.low_frequency_channels, "low_frequency_channels")
        if not set(low) <= set(channels):
            raise ParameterError("low_frequency_channels", low, f"a subset of {channels}")
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "low_frequency_channels", low)
        check_main_time_code(self.main_time_code)
        _check_int("low_frequency_factor", self.low_frequency_factor, 0, 7)
        _check_int("group_time_code", self.group_time_code, GROUP_TIME_CODE_MIN, 255)
        _check_int("channel_execution", self.channel_execution, 0, 1)

    @classmethod
    def for_frequency(cls, channels: tuple[int, ...], frequency_hz: float) -> InitChannelListMode:
        return cls(tuple(channels), main_time_code_for_frequency(frequency_hz))

    @property
    def frequency_hz(self) -> float:
        return frequency_for_main_time_code(self.main_time_code)

    def to_payload(self) -> bytes:
        code = self.main_time_code
        return bytes(
            (
                self.low_frequency_factor,
                _mask(self.channels),
                _mask(self.low_frequency_channels),
                self.group_time_code,
                code >> 8,
                code & 0xFF,
                self.channel_execution,
            )
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> InitChannelListMode:
        _expect_len(cls, payload, 7)
        lf, mask, lf_mask, group, hi, lo, execution = payload
        return cls(_unmask(mask), hi << 8 | lo, lf, _unmask(lf_mask), group, execution)


@dataclass(frozen=True)
class InitChannelListModeAck(_ResultAck):
    COMMAND: ClassVar[int] = Command.INIT_CHANNEL_LIST_MODE_ACK


@dataclass(frozen=True)
class ChannelPulse:
    """One active channel's entry in StartChannelListMode (channel implied by its position)."""

    pulse_width_us: int
    current_mA: int
    mode: int = 0

    def __post_init__(self) -> None:
        check_pulse_width(self.pulse_width_us)
        check_current(self.current_mA)
        _check_int("mode", self.mode, 0, 2)


@dataclass(frozen=True)
class StartChannelListMode:
    """Start or update: one entry per active channel, in ascending channel order."""

    COMMAND: ClassVar[int] = Command.START_CHANNEL_LIST_MODE
    pulses: tuple[ChannelPulse, ...]

    def __post_init__(self) -> None:
        pulses = tuple(self.pulses)
        if not 1 <= len(pulses) <= 8 or not all(isinstance(p, ChannelPulse) for p in pulses):
            raise ParameterError("pulses", self.pulses, "1..8 ChannelPulse entries")
        object.__setattr__(self, "pulses", pulses)

    def to_payload(self) -> bytes:
        out = bytearray()
        for p in self.pulses:
            out += bytes((p.mode, p.pulse_width_us >> 8, p.pulse_width_us & 0xFF, p.current_mA))
        return bytes(out)

    @classmethod
    def from_payload(cls, payload: bytes) -> StartChannelListMode:
        if not payload or len(payload) % 4 or len(payload) > 32:
            raise MalformedPayload(cls.COMMAND, payload, "expected 4 bytes per channel, 1..8")
        entries = [payload[i : i + 4] for i in range(0, len(payload), 4)]
        return cls(tuple(ChannelPulse(e[1] << 8 | e[2], e[3], e[0]) for e in entries))


@dataclass(frozen=True)
class StartChannelListModeAck(_ResultAck):
    COMMAND: ClassVar[int] = Command.START_CHANNEL_LIST_MODE_ACK


@dataclass(frozen=True)
class StopChannelListMode(_Empty):
    COMMAND: ClassVar[int] = Command.STOP_CHANNEL_LIST_MODE


@dataclass(frozen=True)
class StopChannelListModeAck(_ResultAck):
    COMMAND: ClassVar[int] = Command.STOP_CHANNEL_LIST_MODE_ACK


@dataclass(frozen=True)
class SinglePulse:
    """One pulse on `channel` (1-8; sent as 0-7)."""

    COMMAND: ClassVar[int] = Command.SINGLE_PULSE
    channel: int
    pulse_width_us: int
    current_mA: int

    def __post_init__(self) -> None:
        _check_int("channel", self.channel, 1, 8)
        check_pulse_width(self.pulse_width_us)
        check_current(self.current_mA)

    def to_payload(self) -> bytes:
        pw = self.pulse_width_us
        return bytes((self.channel - 1, pw >> 8, pw & 0xFF, self.current_mA))

    @classmethod
    def from_payload(cls, payload: bytes) -> SinglePulse:
        _expect_len(cls, payload, 4)
        return cls(payload[0] + 1, payload[1] << 8 | payload[2], payload[3])


@dataclass(frozen=True)
class SinglePulseAck(_ResultAck):
    COMMAND: ClassVar[int] = Command.SINGLE_PULSE_ACK


@dataclass(frozen=True)
class StimulationError:
    """Device -> PC: stimulation stopped (see ErrorCode); the device is back in start mode."""

    COMMAND: ClassVar[int] = Command.STIMULATION_ERROR
    code: int

    def __post_init__(self) -> None:
        _check_int("code", self.code, -128, 127)

    def to_payload(self) -> bytes:
        return bytes((self.code & 0xFF,))

    @classmethod
    def from_payload(cls, payload: bytes) -> StimulationError:
        _expect_len(cls, payload, 1)
        return cls(_int8(payload[0]))


MESSAGE_TYPES: dict[int, type] = {
    cls.COMMAND: cls
    for cls in (
        Init,
        InitAck,
        UnknownCommand,
        Watchdog,
        GetStimulationMode,
        GetStimulationModeAck,
        InitChannelListMode,
        InitChannelListModeAck,
        StartChannelListMode,
        StartChannelListModeAck,
        StopChannelListMode,
        StopChannelListModeAck,
        SinglePulse,
        SinglePulseAck,
        StimulationError,
    )
}

# The ack each PC -> device command is answered with (Watchdog has none).
ACK_FOR: dict[int, int] = {
    Command.GET_STIMULATION_MODE: Command.GET_STIMULATION_MODE_ACK,
    Command.INIT_CHANNEL_LIST_MODE: Command.INIT_CHANNEL_LIST_MODE_ACK,
    Command.START_CHANNEL_LIST_MODE: Command.START_CHANNEL_LIST_MODE_ACK,
    Command.STOP_CHANNEL_LIST_MODE: Command.STOP_CHANNEL_LIST_MODE_ACK,
    Command.SINGLE_PULSE: Command.SINGLE_PULSE_ACK,
}
COMMAND_FOR_ACK: dict[int, int] = {ack: cmd for cmd, ack in ACK_FOR.items()}


class _FrameLike(Protocol):
    @property
    def command(self) -> int: ...
    @property
    def payload(self) -> bytes: ...


def decode_message(frame: _FrameLike) -> object:
    """The typed message of a frame; MalformedPayload if its payload does not fit."""
    cls = MESSAGE_TYPES.get(frame.command)
    if cls is None:
        raise UnsupportedCommand(frame.command)
    try:
        return cls.from_payload(bytes(frame.payload))  # type: ignore[attr-defined]
    except ParameterError as exc:
        raise MalformedPayload(frame.command, bytes(frame.payload), str(exc)) from exc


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


__all__ = [
    "ACK_FOR",
    "CHANNELS",
    "COMMAND_FOR_ACK",
    "CURRENT_MAX_MA",
    "FREQUENCY_MAX_HZ",
    "FREQUENCY_MIN_HZ",
    "MAIN_TIME_CODE_MAX",
    "MAIN_TIME_CODE_MIN",
    "MESSAGE_TYPES",
    "PULSE_WIDTH_MAX_US",
    "PULSE_WIDTH_MIN_US",
    "ChannelPulse",
    "Command",
    "ErrorCode",
    "GetStimulationMode",
    "GetStimulationModeAck",
    "Init",
    "InitAck",
    "InitChannelListMode",
    "InitChannelListModeAck",
    "MalformedPayload",
    "Message",
    "ParameterError",
    "ProtocolError",
    "Result",
    "SinglePulse",
    "SinglePulseAck",
    "StartChannelListMode",
    "StartChannelListModeAck",
    "StimulationError",
    "StimulationMode",
    "StopChannelListMode",
    "StopChannelListModeAck",
    "UnknownCommand",
    "UnsupportedCommand",
    "Watchdog",
    "check_channels",
    "check_current",
    "check_frequency",
    "check_main_time_code",
    "check_pulse_width",
    "decode_message",
    "error_meaning",
    "frequency_for_main_time_code",
    "group_time_ms",
    "main_time_code_for_frequency",
    "main_time_ms",
    "result_meaning",
]
