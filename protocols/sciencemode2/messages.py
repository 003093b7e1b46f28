"""ScienceMode2 typed messages, payload layouts and parameter validation (pure).

Every message is a frozen dataclass with a `COMMAND` number, `to_payload()` and
`from_payload(payload)`. Values are validated when the message is built, so nothing invalid
can reach the encoder: a bad value raises `ParameterError` (a ValueError) naming the parameter.
`decode_message(frame)` turns a decoded frame into its message and raises `MalformedPayload`
for a payload that does not fit the command, `UnsupportedCommand` for a command it does not know.

Limits and the project's choices on them: `protocols.sciencemode2.params`. Here:
- Channels are 1-8 in this API; SinglePulse sends channel - 1 (0-7) on the wire.
- 16-bit fields are MSB first (the tables and all drivers; the text's "little endian" is wrong).
- Payloads: Init carries one byte (protocol version), UnknownCommand one byte (the command
  number it did not know), GetStimulationModeAck two bytes (result, mode) when the result is 0
  and only the result otherwise (vendor 4.2: "if Result != 0, then byte 8 = stop byte"). Every
  other answer carries only its result, so a refusal always decodes as a NACK, never a bad frame.
- InitChannelListMode: channel execution 1 ("as fast as possible") is refused, the vendor marks
  it "not yet implemented" (Table 2).

Defined here: the connection messages (4.1), GetStimulationMode and its ack, StimulationError,
the command tables and `decode_message`. The stimulation commands (4.3) are in
`protocols.sciencemode2.stimulation`, the shared payload shapes in
`protocols.sciencemode2.payload`; all are importable from `protocols.sciencemode2`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

from protocols.sciencemode2.params import (
    Command,
    MalformedPayload,
    ParameterError,
    Result,
    StimulationMode,
    UnsupportedCommand,
    check_int,
)
from protocols.sciencemode2.payload import (
    EmptyMessage,
    ResultAck,
    expect_len,
    int8,
)
from protocols.sciencemode2.stimulation import (
    InitChannelListMode,
    InitChannelListModeAck,
    SinglePulse,
    SinglePulseAck,
    StartChannelListMode,
    StartChannelListModeAck,
    StopChannelListMode,
    StopChannelListModeAck,
)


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
        expect_len(cls, payload, 1)
        return cls(payload[0])


@dataclass(frozen=True)
class InitAck(ResultAck):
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
        expect_len(cls, payload, 1)
        return cls(payload[0])


@dataclass(frozen=True)
class Watchdog(EmptyMessage):
    COMMAND: ClassVar[int] = Command.WATCHDOG


@dataclass(frozen=True)
class GetStimulationMode(EmptyMessage):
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
            expect_len(cls, payload, 1)  # a refusal carries nothing after the result
            return cls(int8(payload[0]), None)
        expect_len(cls, payload, 2)
        return cls(int8(payload[0]), payload[1])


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
        expect_len(cls, payload, 1)
        return cls(int8(payload[0]))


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
