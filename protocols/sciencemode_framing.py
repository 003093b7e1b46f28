"""The byte framing ScienceMode2 (RehaStim2) and ScienceMode4 (P24 / RehaMove3) share: start,
stop and escape bytes, the stuffing rule, and the stream decoder's scan and resynchronisation.

Pure codec: no IO, threads or clocks. What differs per protocol (header layout, checksum,
length rule, packet numbering) is each module's own `_parse(buf, start)`: it returns a
(frame, end index), a `Rejected`, or `INCOMPLETE` for the candidate at buf[start], and the
decoder here does the rest. Both vendor documents (ScienceMode2 v1.24 section 4; the
ScienceMode4 C library's smpt_packet_internal.c) use F0 / 0F / 81 with XOR 0x55.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

START = 0xF0
STOP = 0x0F
ESCAPE = 0x81
XOR = 0x55
STUFFED = frozenset((START, STOP, ESCAPE))
# Bytes that may follow an escape inside the body: the stuffed forms of F0, 0F, 81.
ESCAPED = frozenset(b ^ XOR for b in STUFFED)
# Reasons a candidate frame is dropped (keys of StreamDecoder.dropped).
DROP_REASONS = ("bad_header", "bad_escape", "truncated", "too_long", "bad_length", "bad_crc")
INCOMPLETE = object()  # _parse: the candidate may still become a frame; wait for more bytes


def crc_table(width: int, poly: int) -> tuple[int, ...]:
    """The byte lookup table of an MSB-first (not reflected) CRC of `width` bits: ScienceMode2
    uses CRC-8 poly 0x07, ScienceMode4 CRC-16 poly 0x1021."""
    top, mask = 1 << (width - 1), (1 << width) - 1
    table = []
    for value in range(256):
        crc = value << (width - 8)
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & mask if crc & top else (crc << 1) & mask
        table.append(crc)
    return tuple(table)


def assemble(header: tuple[int, ...], body: bytes) -> bytes:
    """A frame: F0, each header byte always escaped (`81, b^55`, whatever its value), the
    stuffed body, 0F."""
    out = bytearray((START,))
    for value in header:
        out += bytes((ESCAPE, value ^ XOR))
    return bytes(out + body + bytes((STOP,)))


def read_header(buf: bytearray, start: int, count: int) -> object:
    """The `count` always-escaped header bytes after the F0 at buf[start], unescaped (a list),
    a Rejected("bad_header") at the first missing escape, or INCOMPLETE. Position-aware: the
    byte after each escape is a value, even when it is F0 or 0F."""
    values = []
    for k in range(count):
        i = start + 1 + 2 * k
        if i >= len(buf):
            return INCOMPLETE
        if buf[i] != ESCAPE:
            return Rejected("bad_header", bytes(buf[start : i + 1]))
        if i + 1 >= len(buf):
            return INCOMPLETE
        values.append(buf[i + 1] ^ XOR)
    return values


def stuff(data: bytes) -> bytes:
    """Escape F0, 0F and 81 as `81, b^55`; every other byte passes unchanged."""
    out = bytearray()
    for byte in data:
        if byte in STUFFED:
            out += bytes((ESCAPE, byte ^ XOR))
        else:
            out.append(byte)
    return bytes(out)


def unstuff(data: bytes) -> bytes:
    """Inverse of `stuff`; raises ValueError on a raw F0/0F or a bad escape sequence."""
    out = bytearray()
    i = 0
    while i < len(data):
        byte = data[i]
        if byte == ESCAPE:
            if i + 1 >= len(data) or data[i + 1] not in ESCAPED:
                raise ValueError(f"bad escape sequence at byte {i}")
            out.append(data[i + 1] ^ XOR)
            i += 2
            continue
        if byte in (START, STOP):
            raise ValueError(f"unescaped 0x{byte:02X} at byte {i}")
        out.append(byte)
        i += 1
    return bytes(out)


def scan_body(buf: bytearray, start: int, body_start: int, max_body: int) -> object:
    """The index of the stop byte ending the stuffed body that begins at `body_start` (the
    candidate began at `start`), a Rejected (F0 inside, even right after an escape: truncated;
    bad escape; longer than `max_body` stuffed bytes) or INCOMPLETE. ScienceMode2 v1.24 5.2:
    a start byte inside a frame is a packet frame error, bytes are dropped up to it."""
    n = len(buf)
    i = body_start
    while True:
        if i >= n:
            return INCOMPLETE
        byte = buf[i]
        if byte == STOP:
            return i
        if byte == START:
            return Rejected("truncated", bytes(buf[start:i]))
        if byte == ESCAPE:
            if i + 1 >= n:
                return INCOMPLETE
            if buf[i + 1] == START:  # cut after an escape: the next frame began (5.2)
                return Rejected("truncated", bytes(buf[start : i + 1]))
            if buf[i + 1] not in ESCAPED:
                return Rejected("bad_escape", bytes(buf[start : i + 2]))
            i += 2
        else:
            i += 1
        if i - body_start > max_body:
            return Rejected("too_long", bytes(buf[start:i]))


@dataclass(frozen=True)
class Frame:
    """A decoded frame: packet number, command and the unstuffed payload. Each protocol's
    Frame subclasses it and sets ENCODE (its `encode(packet_number, command, payload)`)."""

    ENCODE: ClassVar[Callable[[int, int, bytes], bytes]]
    packet_number: int
    command: int
    payload: bytes = b""

    def encode(self) -> bytes:
        return type(self).ENCODE(self.packet_number, self.command, self.payload)


@dataclass(frozen=True)
class Rejected:
    """A dropped candidate frame. packet_number/command are best-effort (unverified) and only
    set for complete frames dropped for a bad length or CRC, so a device can answer them with
    a transfer error."""

    reason: str
    raw: bytes
    packet_number: int | None = None
    command: int | None = None


class StreamDecoder:
    """Arbitrary chunks of a byte stream in, frames out; never raises on bad input.

    A candidate starts at every raw F0; a failed candidate is counted by reason and scanning
    restarts at the byte after its F0, so a valid frame inside rejected bytes is still found.
    `dropped` counts rejected candidates by reason (DROP_REASONS), `garbage_bytes` the bytes
    outside valid frames, `frames` the frames returned; `on_reject` sees every Rejected.
    Subclasses set `_parse` (the protocol's candidate parser, a staticmethod).
    """

    _parse: ClassVar[Callable[[bytearray, int], object]]

    def __init__(self, on_reject: Callable[[Rejected], None] | None = None) -> None:
        self._buf = bytearray()
        self.on_reject = on_reject
        self.dropped: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.garbage_bytes = 0
        self.frames = 0

    @property
    def pending(self) -> int:
        """Bytes held back as the beginning of a possible frame."""
        return len(self._buf)

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data: bytes) -> list[Any]:
        self._buf += data
        buf = self._buf
        out: list[Any] = []
        pos = 0
        while True:
            start = buf.find(START, pos)
            if start < 0:
                self.garbage_bytes += len(buf) - pos
                pos = len(buf)
                break
            self.garbage_bytes += start - pos
            result = self._parse(buf, start)
            if result is INCOMPLETE:
                pos = start
                break
            if isinstance(result, Rejected):
                self.dropped[result.reason] += 1
                self.garbage_bytes += 1  # the F0 that began it; the rest is scanned again
                if self.on_reject is not None:
                    self.on_reject(result)
                pos = start + 1
                continue
            frame, end = result  # type: ignore[misc]
            out.append(frame)
            self.frames += 1
            pos = end
        del buf[:pos]
        return out
