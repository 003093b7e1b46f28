"""ScienceMode4 mid-level messages: Ml_Init, the pulse points and Ml_Update, Ml_Get_Current_Data.

Layouts from the vendor's C library (smpt_ml_packet_client.c, smpt_ml_packet_utils.c,
smpt_ll_packet_client.c for the points, smpt_ml_packet_validity.c for the load limit):
- Ml_Update: a channel-enable byte (bit i = channel i+1), then per enabled channel in ascending
  order: `(points - 1) << 4 | ramp`, the period as a 15-bit code (ms x 2, or x 4 with double
  accuracy) shifted left by one with the accuracy flag in bit 0 (two bytes, MSB first), then 4
  bytes per point: time [us] 12 bits, current code `mA x 2 + 300` 10 bits, interpolation 2 bits.
- Ml_Get_Current_Data with data selection 4 (Smpt_Ml_Data_Channels) answers a running-channel
  bit mask and 8 channel states as nibbles (low nibble first) in 4 bytes; selection 2
  (Smpt_Ml_Data_Stimulation) one byte: bit 4 running, bits 0-3 electrode error on channels 1-4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from protocols.sciencemode4.params import (
    CHANNELS,
    CURRENT_MAX_MA,
    PERIOD_MAX_MS,
    PERIOD_MIN_MS,
    POINT_TIME_MAX_US,
    POINT_TIME_MIN_US,
    POINTS_MAX,
    ChannelState,
    Command,
    DataSelection,
    MalformedPayload,
    ParameterError,
    Result,
    check_int,
    expect_length,
)


@dataclass(frozen=True)
class MlInit:
    """Mid level on: switches the high voltage on (the device needs 2 x 40 ms)."""

    COMMAND: ClassVar[int] = Command.ML_INIT
    stop_all_channels_on_error: bool = True

    def to_payload(self) -> bytes:
        return bytes((int(bool(self.stop_all_channels_on_error)),))

    @classmethod
    def from_payload(cls, payload: bytes) -> MlInit:
        expect_length(cls, payload, 1)
        return cls(bool(payload[0]))


@dataclass(frozen=True)
class Point:
    """One point of a pulse shape: duration [us], current [mA, sign = polarity, 0.5 mA steps]."""

    time_us: int
    current_mA: float
    interpolation: int = 0

    def __post_init__(self) -> None:
        t = check_int("point time_us", self.time_us, 0, POINT_TIME_MAX_US)
        if 0 < t < POINT_TIME_MIN_US:
            raise ParameterError("point time_us", t, f"0 or {POINT_TIME_MIN_US}-4095 us")
        c = self.current_mA
        if isinstance(c, bool) or not isinstance(c, int | float) or abs(c) > CURRENT_MAX_MA:
            raise ParameterError("point current_mA", c, "-150 to 150 mA")
        if round(c * 2) != c * 2:
            raise ParameterError("point current_mA", c, "a multiple of 0.5 mA")
        check_int("point interpolation", self.interpolation, 0, 3)

    def to_bytes(self) -> bytes:
        code = round(self.current_mA * 2) + 300
        t = self.time_us
        return bytes(
            (t >> 4, ((t << 4) & 0xF0) | ((code >> 6) & 0x0F), (code << 2) & 0xFC,
             (self.interpolation << 5) & 0x60)
        )  # fmt: skip

    @classmethod
    def from_bytes(cls, raw: bytes) -> Point:
        t = (raw[0] << 4) | (raw[1] >> 4)
        code = ((raw[1] & 0x0F) << 6) | (raw[2] >> 2)
        current = (code - 300) / 2
        if abs(current) > CURRENT_MAX_MA:
            raise ParameterError("point current code", code, "0-600 (-150 to 150 mA)")
        return cls(t, int(current) if current == int(current) else current, (raw[3] >> 5) & 3)


def biphasic(pulse_width_us: int, current_mA: float) -> tuple[Point, ...]:
    """The mid level's point shape for one symmetric biphasic pulse (pulse width per phase, as
    the RehaStim2 delivers it): a positive then a negative phase of the same charge."""
    return (Point(pulse_width_us, current_mA), Point(pulse_width_us, -current_mA))


@dataclass(frozen=True)
class ChannelConfig:
    """One channel of an Ml_Update: period [ms] between pulse patterns, ramp, points."""

    period_ms: float
    points: tuple[Point, ...]
    ramp: int = 0
    double_period_accuracy: bool = False

    def __post_init__(self) -> None:
        if not 1 <= len(self.points) <= POINTS_MAX:
            raise ParameterError("points", len(self.points), "1-16 points")
        check_int("ramp", self.ramp, 0, 15)
        scale = 4 if self.double_period_accuracy else 2
        p = self.period_ms
        top = PERIOD_MAX_MS / (2 if self.double_period_accuracy else 1)
        if isinstance(p, bool) or not isinstance(p, int | float) or not 1 / scale <= p <= top:
            raise ParameterError("period_ms", p, f"{1 / scale:g}-{top:g} ms")
        if round(p * scale) != p * scale:
            raise ParameterError("period_ms", p, f"a multiple of {1 / scale:g} ms")

    @property
    def period_code(self) -> int:
        return round(self.period_ms * (4 if self.double_period_accuracy else 2))

    def to_bytes(self) -> bytes:
        code = self.period_code << 1
        head = bytes(
            (((len(self.points) - 1) << 4) | self.ramp, (code >> 8) & 0xFF,
             (code & 0xFE) | int(self.double_period_accuracy))
        )  # fmt: skip
        return head + b"".join(p.to_bytes() for p in self.points)


def period_for_frequency(frequency_hz: float) -> float:
    """The period [ms] on the 0.5 ms grid closest to `frequency_hz`."""
    if isinstance(frequency_hz, bool) or not isinstance(frequency_hz, int | float):
        raise ParameterError("frequency_hz", frequency_hz, "a number")
    if not 1000 / PERIOD_MAX_MS <= frequency_hz <= 1000 / PERIOD_MIN_MS:
        raise ParameterError("frequency_hz", frequency_hz, "0.062-2000 Hz")
    return max(PERIOD_MIN_MS, round(2000 / frequency_hz) / 2)


@dataclass(frozen=True)
class MlUpdate:
    """Start or change stimulation: channel number (1-8) -> ChannelConfig; channels not given
    are disabled (an update with none enabled stops the pulses, the mid level stays on)."""

    COMMAND: ClassVar[int] = Command.ML_UPDATE
    channels: tuple[tuple[int, ChannelConfig], ...] = ()

    def __post_init__(self) -> None:
        chans = tuple(sorted(self.channels, key=lambda c: c[0]))
        numbers = [check_int("channel", ch, 1, 8) for ch, _ in chans]
        if len(set(numbers)) != len(numbers):
            raise ParameterError("channels", numbers, "each channel once")
        for _, cfg in chans:
            if not isinstance(cfg, ChannelConfig):
                raise ParameterError("channel config", cfg, "a ChannelConfig")
        # smpt_ml_packet_validity.c: the pulses (+ 60 us per pattern) must fit in each second
        load = sum((sum(p.time_us for p in c.points) + 60) / c.period_ms for _, c in chans)
        if math.ceil(load) >= 1000:
            raise ParameterError("pulse load", f"{load:.0f} ms/s", "below 1000 ms per second")
        object.__setattr__(self, "channels", chans)

    def config(self, channel: int) -> ChannelConfig | None:
        return dict(self.channels).get(channel)

    def to_payload(self) -> bytes:
        mask = sum(1 << (ch - 1) for ch, _ in self.channels)
        return bytes((mask,)) + b"".join(cfg.to_bytes() for _, cfg in self.channels)

    @classmethod
    def from_payload(cls, payload: bytes) -> MlUpdate:
        expect_length(cls, payload, 1, exact=False)
        mask, i, out = payload[0], 1, []
        try:
            for ch in CHANNELS:
                if not mask & (1 << (ch - 1)):
                    continue
                expect_length(cls, payload[i:], 3, exact=False)
                head, hi, lo = payload[i], payload[i + 1], payload[i + 2]
                i += 3
                n, ramp, double = (head >> 4) + 1, head & 0x0F, bool(lo & 1)
                code = ((hi << 8) | (lo & 0xFE)) >> 1
                raw = payload[i : i + 4 * n]
                expect_length(cls, raw, 4 * n)
                i += 4 * n
                points = tuple(Point.from_bytes(raw[k : k + 4]) for k in range(0, 4 * n, 4))
                period = code / (4 if double else 2)
                out.append((ch, ChannelConfig(period, points, ramp, double)))
        except ParameterError as exc:
            raise MalformedPayload(cls.COMMAND, payload, str(exc)) from None
        if i != len(payload):
            raise MalformedPayload(cls.COMMAND, payload, f"{len(payload) - i} bytes left over")
        return cls(tuple(out))


@dataclass(frozen=True)
class MlGetCurrentData:
    """The mid level's keep-alive and status request (vendor: at least every 2 s)."""

    COMMAND: ClassVar[int] = Command.ML_GET_CURRENT_DATA
    data_selection: int = DataSelection.CHANNELS

    def __post_init__(self) -> None:
        if self.data_selection not in (DataSelection.STIMULATION, DataSelection.CHANNELS):
            raise ParameterError("data_selection", self.data_selection, "2 or 4")

    def to_payload(self) -> bytes:
        return bytes((self.data_selection,))

    @classmethod
    def from_payload(cls, payload: bytes) -> MlGetCurrentData:
        expect_length(cls, payload, 1)
        try:
            return cls(payload[0])
        except ParameterError as exc:
            raise MalformedPayload(cls.COMMAND, payload, str(exc)) from None


@dataclass(frozen=True)
class MlGetCurrentDataAck:
    """Per channel 1-8: running or not, and its state (ChannelState); nothing after a result
    other than successful."""

    COMMAND: ClassVar[int] = Command.ML_GET_CURRENT_DATA_ACK
    result: int = Result.SUCCESSFUL
    data_selection: int = DataSelection.CHANNELS
    running: tuple[bool, ...] = (False,) * 8
    states: tuple[int, ...] = (ChannelState.OK,) * 8

    def __post_init__(self) -> None:
        check_int("result", self.result, 0, 255)
        if len(self.running) != 8 or len(self.states) != 8:
            raise ParameterError("running/states", (self.running, self.states), "8 entries")
        for s in self.states:
            check_int("channel state", s, 0, 15)
        if self.data_selection == DataSelection.STIMULATION:
            if (
                len(set(self.running)) != 1
                or any(s > 1 for s in self.states)
                or any(self.states[4:])
            ):
                raise ParameterError("states", self.states, "selection 2: one running flag")
        elif self.data_selection != DataSelection.CHANNELS:
            raise ParameterError("data_selection", self.data_selection, "2 or 4")

    @property
    def ok(self) -> bool:
        return self.result == Result.SUCCESSFUL

    @property
    def stimulating(self) -> bool:
        return any(self.running)

    def faults(self) -> dict[int, int]:
        """Channel -> state for every channel not OK."""
        return {ch: s for ch, s in zip(CHANNELS, self.states, strict=True) if s}

    def to_payload(self) -> bytes:
        if not self.ok:
            return bytes((self.result,))
        head = bytes((self.result, self.data_selection))
        if self.data_selection == DataSelection.STIMULATION:
            errors = sum(1 << i for i, s in enumerate(self.states[:4]) if s)
            return head + bytes(((0x10 if self.running[0] else 0) | errors,))
        mask = sum(1 << i for i, r in enumerate(self.running) if r)
        nibbles = bytes(self.states[k] | (self.states[k + 1] << 4) for k in range(0, 8, 2))
        return head + bytes((mask,)) + nibbles

    @classmethod
    def from_payload(cls, payload: bytes) -> MlGetCurrentDataAck:
        expect_length(cls, payload, 1, exact=False)
        if payload[0] != Result.SUCCESSFUL:
            expect_length(cls, payload, 1)
            return cls(payload[0])
        expect_length(cls, payload, 2, exact=False)
        sel = payload[1]
        if sel == DataSelection.STIMULATION:
            expect_length(cls, payload, 3)
            b = payload[2]
            states = tuple((b >> i) & 1 for i in range(4)) + (0,) * 4
            return cls(0, sel, (bool(b & 0x10),) * 8, states)
        if sel == DataSelection.CHANNELS:
            expect_length(cls, payload, 7)
            mask = payload[2]
            states = tuple(payload[3 + k // 2] >> (4 * (k % 2)) & 0x0F for k in range(8))
            return cls(0, sel, tuple(bool(mask >> i & 1) for i in range(8)), states)
        raise MalformedPayload(cls.COMMAND, payload, f"data selection {sel} not supported")
