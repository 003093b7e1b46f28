"""ScienceMode2 stimulation commands (vendor 4.3: channel list mode and single pulse) and their
acks, as typed messages (pure; see `protocols.sciencemode2.messages` for the conventions:
channels 1-8 in this API, 16-bit fields MSB first, values validated when built). Exported by
`protocols.sciencemode2`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from protocols.sciencemode2.params import (
    GROUP_TIME_CODE_MIN,
    Command,
    MalformedPayload,
    ParameterError,
    check_channels,
    check_current,
    check_int,
    check_main_time_code,
    check_pulse_width,
    frequency_for_main_time_code,
    main_time_code_for_frequency,
)
from protocols.sciencemode2.payload import EmptyMessage, ResultAck, expect_len, mask, unmask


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
                mask(self.channels),
                mask(self.low_frequency_channels),
                self.group_time_code,
                code >> 8,
                code & 0xFF,
                self.channel_execution,
            )
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> InitChannelListMode:
        expect_len(cls, payload, 7)
        lf, mask, lf_mask, group, hi, lo, execution = payload
        return cls(unmask(mask), hi << 8 | lo, lf, unmask(lf_mask), group, execution)


@dataclass(frozen=True)
class InitChannelListModeAck(ResultAck):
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
class StartChannelListModeAck(ResultAck):
    COMMAND: ClassVar[int] = Command.START_CHANNEL_LIST_MODE_ACK


@dataclass(frozen=True)
class StopChannelListMode(EmptyMessage):
    COMMAND: ClassVar[int] = Command.STOP_CHANNEL_LIST_MODE


@dataclass(frozen=True)
class StopChannelListModeAck(ResultAck):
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
        expect_len(cls, payload, 4)
        return cls(payload[0] + 1, payload[1] << 8 | payload[2], payload[3])


@dataclass(frozen=True)
class SinglePulseAck(ResultAck):
    COMMAND: ClassVar[int] = Command.SINGLE_PULSE_ACK
