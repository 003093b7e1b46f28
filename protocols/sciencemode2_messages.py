"""ScienceMode2 typed messages, payload layouts and parameter validation (pure).

Every message is a frozen dataclass with a `COMMAND` number, `to_payload()` and
`from_payload(payload)`. Values are validated when the message is built, so nothing invalid
can reach the encoder: a bad value raises `ParameterError` (a ValueError) naming the parameter.
`decode_message(frame)` turns a decoded frame into its message and raises `MalformedPayload`
for a payload that does not fit the command, `UnsupportedCommand` for a command it does not know.

Limits and the project's choices on them: `protocols.sciencemode2_params`. Here:
- Channels are 1-8 in this API; SinglePulse sends channel - 1 (0-7) on the wire.
- 16-bit fields are MSB first (the tables and all drivers; the text's "little endian" is wrong).
- Payloads: Init carries one byte (protocol version), UnknownCommand one byte (the command
  number it did not know), GetStimulationModeAck two bytes (result, mode) when the result is 0
  and only the result otherwise (vendor 4.2: "if Result != 0, then byte 8 = stop byte"). Every
  other answer carries only its result, so a refusal always decodes as a NACK, never a bad frame.
- InitChannelListMode: channel execution 1 ("as fast as possible") is refused, the vendor marks
  it "not yet implemented" (Table 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

from protocols.sciencemode2_params import (
    CHANNELS,
    GROUP_TIME_CODE_MIN,
    Command,
    MalformedPayload,
    ParameterError,
    Result,
    StimulationMode,
    UnsupportedCommand,
    check_channels,
    check_current,
    check_int,
    check_main_time_code,
    check_pulse_width,
    frequency_for_main_time_code,
    main_time_code_for_frequency,
)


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
        check_int("result", self.result, -128, 127)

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
        check_int("version", self.version, 0, 255)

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
        check_int("command", self.command, 0, 255)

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
    """The device's stimulation mode; `mode` is None when the result is not 0 (vendor 4.2: an
    error answer ends after the result byte)."""

    COMMAND: ClassVar[int] = Command.GET_STIMULATION_MODE_ACK
    result: int = 0
    mode: int | None = StimulationMode.START

    def __post_init__(self) -> None:
        check_int("result", self.result, -128, 127)
        if self.result != Result.OK:
            object.__setattr__(self, "mode", None)
        else:
            check_int("mode", self.mode, 0, 2)

    @property
    def ok(self) -> bool:
        return self.result == Result.OK

    def to_payload(self) -> bytes:
        if self.mode is None:
            return bytes((self.result & 0xFF,))
        return bytes((self.result & 0xFF, self.mode))

    @classmethod
    def from_payload(cls, payload: bytes) -> GetStimulationModeAck:
        if payload and payload[0] != Result.OK:
            _expect_len(cls, payload, 1)  # a refusal carries nothing after the result
            return cls(_int8(payload[0]), None)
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
        check_int("low_frequency_factor", self.low_frequency_factor, 0, 7)
        check_int("group_time_code", self.group_time_code, GROUP_TIME_CODE_MIN, 255)
        if self.channel_execution != 0:
            raise ParameterError(
                "channel_execution",
                self.channel_execution,
                "0 (fixed 1.5 ms slots); 1 is 'not yet implemented' in the firmware (Table 2)",
            )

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
        check_int("mode", self.mode, 0, 2)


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
        check_int("channel", self.channel, 1, 8)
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
        check_int("code", self.code, -128, 127)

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


__all__ = [
    "ACK_FOR",
    "COMMAND_FOR_ACK",
    "MESSAGE_TYPES",
    "ChannelPulse",
    "GetStimulationMode",
    "GetStimulationModeAck",
    "Init",
    "InitAck",
    "InitChannelListMode",
    "InitChannelListModeAck",
    "Message",
    "SinglePulse",
    "SinglePulseAck",
    "StartChannelListMode",
    "StartChannelListModeAck",
    "StimulationError",
    "StopChannelListMode",
    "StopChannelListModeAck",
    "UnknownCommand",
    "Watchdog",
    "decode_message",
]
