"""ScienceMode4 (HASOMED RehaMove3 / RehaStim P24, "SMPT") framing: CRC-16, stuffing, decoder.

Pure codec: bytes in, frames out; no IO, threads or clocks. Typed messages (general and mid
level) live in `protocols.sciencemode4_messages` and are re-exported here, so
`from protocols import sciencemode4 as sm4` gives the whole protocol.

Wire format, from the vendor's C library (ScienceMode4_c_library: smpt_packet_internal.c,
smpt_definitions_internal.h, smpt_definitions_data_types.h; read, nothing copied):

    F0 | 81 len_hi^55 | 81 len_lo^55 | 81 crc_hi^55 | 81 crc_lo^55 | body (stuffed) | 0F

- body = `(pkt# << 2) | cmd bits 9-8`, `cmd bits 7-0`, payload; every body byte equal to F0, 0F
  or 81 is sent as `81, b^55`. Packet numbers are modulo 64, commands 0-1023.
- len = the whole stuffed packet, start and stop byte included (smpt_build_packet).
- crc = CRC-16 polynomial 0x1021, seed 0, not reflected, no final XOR (CRC-16/XMODEM, check
  value of "123456789" 0x31C3) over the stuffed body: from index 9 up to, not including, the
  stop byte (smpt_insert_header, Smpt_Checksum_Start_Index = 9). The library's table loop keeps
  the CRC in a uint32 without masking; only its low 16 bits are sent, which is XMODEM.
- The four header bytes are always sent escaped, so any value (F0, 0F too) may follow an 81
  there: the decoder is position-aware in the header and never resynchronises on them.

Decoder resynchronisation as for ScienceMode2: a candidate starts at every raw F0; a failed
candidate is counted by reason and scanning restarts at the byte after its F0, so a valid frame
inside rejected bytes is still found. Candidates are bounded (1200 bytes, Smpt_Length_Max_Packet_
Size), so the work per input byte is bounded and the decoder never raises on bad input.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocols.sciencemode4_messages import *  # noqa: F403  (typed messages, re-exported)
from protocols.sciencemode4_messages import __all__ as _message_names
from protocols.sciencemode_framing import (  # noqa: F401  (the shared framing, re-exported)
    DROP_REASONS,
    ESCAPE,
    START,
    STOP,
    STUFFED,
    XOR,
    Rejected,
    scan_body,
    stuff,
    unstuff,
)
from protocols.sciencemode_framing import INCOMPLETE as _INCOMPLETE
from protocols.sciencemode_framing import StreamDecoder as _FramingDecoder

HEADER = 9  # start byte + four escaped header bytes
MIN_PACKET = 12  # Smpt_Length_Min_Packet_Size: header, two command bytes, stop
MAX_PACKET = 1200  # Smpt_Length_Max_Packet_Size
PACKET_MODULO = 64
MAX_COMMAND = 1023


def _crc_table() -> tuple[int, ...]:
    table = []
    for value in range(256):
        crc = value << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16/XMODEM: polynomial 0x1021, seed 0, not reflected, no final XOR (check 0x31C3)."""
    crc = 0
    for byte in data:
        crc = (_CRC_TABLE[((crc >> 8) ^ byte) & 0xFF] ^ (crc << 8)) & 0xFFFF
    return crc


def command_word(packet_number: int, command: int) -> bytes:
    """The two command bytes: packet number in bits 7-2 of the first, command bits 9-0."""
    return bytes((((packet_number << 2) & 0xFC) | ((command >> 8) & 0x03), command & 0xFF))


def encode(packet_number: int, command: int, payload: bytes = b"") -> bytes:
    """One complete packet. ValueError on a packet number outside 0-63, a command outside
    0-1023 or a packet longer than 1200 bytes."""
    if not isinstance(packet_number, int) or not 0 <= packet_number < PACKET_MODULO:
        raise ValueError(f"packet_number must be an int in 0-63, got {packet_number!r}")
    if not isinstance(command, int) or not 0 <= command <= MAX_COMMAND:
        raise ValueError(f"command must be an int in 0-1023, got {command!r}")
    body = stuff(command_word(packet_number, command) + bytes(payload))
    length = HEADER + len(body) + 1
    if length > MAX_PACKET:
        raise ValueError(f"packet is {length} bytes, the protocol allows {MAX_PACKET}")
    crc = crc16(body)
    header = bytes(
        (START, ESCAPE, (length >> 8) ^ XOR, ESCAPE, (length & 0xFF) ^ XOR,
         ESCAPE, (crc >> 8) ^ XOR, ESCAPE, (crc & 0xFF) ^ XOR)
    )  # fmt: skip
    return header + body + bytes((STOP,))


def encode_message(packet_number: int, message: Message) -> bytes:  # noqa: F405
    """One packet carrying a typed message (validated when the message was built)."""
    return encode(packet_number, int(message.COMMAND), message.to_payload())


@dataclass(frozen=True)
class Frame:
    """A decoded packet: packet number (0-63), command (0-1023), unstuffed payload."""

    packet_number: int
    command: int
    payload: bytes = b""

    def encode(self) -> bytes:
        return encode(self.packet_number, self.command, self.payload)


def _parse(buf: bytearray, start: int) -> object:
    """(Frame, end index), a Rejected, or _INCOMPLETE for the candidate at buf[start]."""
    n = len(buf)
    for offset in (1, 3, 5, 7):  # the escapes in front of the length and CRC bytes
        if start + offset >= n:
            return _INCOMPLETE
        if buf[start + offset] != ESCAPE:
            return Rejected("bad_header", bytes(buf[start : start + offset + 1]))
    if start + HEADER > n:
        return _INCOMPLETE
    length = ((buf[start + 2] ^ XOR) << 8) | (buf[start + 4] ^ XOR)
    checksum = ((buf[start + 6] ^ XOR) << 8) | (buf[start + 8] ^ XOR)
    i = scan_body(buf, start, start + HEADER, MAX_PACKET - 1 - HEADER)  # stop byte within
    if not isinstance(i, int):
        return i  # Rejected or _INCOMPLETE
    body = bytes(buf[start + HEADER : i])
    raw = bytes(buf[start : i + 1])
    plain = unstuff(body)  # cannot fail: every escape was checked above
    pkt = plain[0] >> 2 if plain else None
    cmd = ((plain[0] & 0x03) << 8) | plain[1] if len(plain) > 1 else None
    if length != len(raw) or len(plain) < 2:
        return Rejected("bad_length", raw, pkt, cmd)
    if crc16(body) != checksum:
        return Rejected("bad_crc", raw, pkt, cmd)
    return Frame(pkt, cmd, plain[2:]), i + 1  # type: ignore[arg-type]


class StreamDecoder(_FramingDecoder):
    """Arbitrary chunks of a byte stream in, ScienceMode4 packets out; never raises on bad
    input (the scan and counters: `protocols.sciencemode_framing.StreamDecoder`)."""

    _parse = staticmethod(_parse)


__all__ = [
    "DROP_REASONS",
    "MAX_PACKET",
    "PACKET_MODULO",
    "Frame",
    "Rejected",
    "StreamDecoder",
    "command_word",
    "crc16",
    "encode",
    "encode_message",
    "stuff",
    "unstuff",
    *_message_names,
]
