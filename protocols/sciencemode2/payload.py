"""ScienceMode2 payload building blocks shared by the typed messages (pure): channel bit masks,
the signed result byte, the length check, and the two payload shapes most commands have (none,
or one result byte). Used by `protocols.sciencemode2.messages` and
`protocols.sciencemode2.stimulation`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

from protocols.sciencemode2.params import CHANNELS, MalformedPayload, Result, check_int


def mask(channels: tuple[int, ...]) -> int:
    return sum(1 << (ch - 1) for ch in channels)


def unmask(mask: int) -> tuple[int, ...]:
    return tuple(ch for ch in CHANNELS if mask & (1 << (ch - 1)))


def int8(value: int) -> int:
    return value - 256 if value > 127 else value


class Message(Protocol):
    COMMAND: ClassVar[int]

    def to_payload(self) -> bytes: ...


def expect_len(cls: type, payload: bytes, *lengths: int) -> None:
    if len(payload) not in lengths:
        want = " or ".join(str(n) for n in lengths)
        raise MalformedPayload(cls.COMMAND, payload, f"{len(payload)} bytes, expected {want}")  # type: ignore[attr-defined]


@dataclass(frozen=True)
class EmptyMessage:
    COMMAND: ClassVar[int] = -1

    def to_payload(self) -> bytes:
        return b""

    @classmethod
    def from_payload(cls, payload: bytes) -> EmptyMessage:
        expect_len(cls, payload, 0)
        return cls()


@dataclass(frozen=True)
class ResultAck:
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
    def from_payload(cls, payload: bytes) -> ResultAck:
        expect_len(cls, payload, 1)
        return cls(int8(payload[0]))
