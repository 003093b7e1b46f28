"""ScienceMode4 (HASOMED RehaMove3 / RehaStim P24, "SMPT") framing: CRC-16, stuffing, decoder.

Pure codec: bytes in, frames out; no IO, threads or clocks. Typed messages (general and mid
level) live in `protocols.sciencemode4.messages` and `.midlevel`, the numbers and limits in
`.params`, the shared byte framing in `protocols.sciencemode_framing`;
`from protocols import sciencemode4 as sm4` gives the whole protocol (the package's API).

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

from protocols import sciencemode_framing as framing
from protocols.sciencemode4.params import Message

HEADER = 9  # start byte + four escaped header bytes
MIN_PACKET = 12  # Smpt_Length_Min_Packet_Size: header, two command bytes, stop
MAX_PACKET = 1200  # Smpt_Length_Max_Packet_Size
PACKET_MODULO = 64
MAX_COMMAND = 1023


_CRC_TABLE = framing.crc_table(16, 0x1021)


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
    body = framing.stuff(command_word(packet_number, command) + bytes(payload))
    length = HEADER + len(body) + 1
    if length > MAX_PACKET:
        raise ValueError(f"packet is {length} bytes, the protocol allows {MAX_PACKET}")
    crc = crc16(body)
    return framing.assemble((length >> 8, length & 0xFF, crc >> 8, crc & 0xFF), body)


def encode_message(packet_number: int, message: Message) -> bytes:
    """One packet carrying a typed message (validated when the message was built)."""
    return encode(packet_number, int(message.COMMAND), message.to_payload())


class Frame(framing.Frame):
    """A decoded packet: packet number (0-63), command (0-1023), unstuffed payload."""

    ENCODE = staticmethod(encode)


def _parse(buf: bytearray, start: int) -> object:
    """(Frame, end index), a Rejected, or INCOMPLETE for the candidate at buf[start]."""
    header = framing.read_header(buf, start, 4)  # length hi, lo, crc hi, lo
    if not isinstance(header, list):
        return header  # Rejected or INCOMPLETE
    length, checksum = header[0] << 8 | header[1], header[2] << 8 | header[3]
    i = framing.scan_body(buf, start, start + HEADER, MAX_PACKET - 1 - HEADER)  # stop byte within
    if not isinstance(i, int):
        return i  # Rejected or INCOMPLETE
    body = bytes(buf[start + HEADER : i])
    raw = bytes(buf[start : i + 1])
    plain = framing.unstuff(body)  # cannot fail: every escape was checked above
    pkt = plain[0] >> 2 if plain else None
    cmd = ((plain[0] & 0x03) << 8) | plain[1] if len(plain) > 1 else None
    if length != len(raw) or len(plain) < 2:
        return framing.Rejected("bad_length", raw, pkt, cmd)
    if crc16(body) != checksum:
        return framing.Rejected("bad_crc", raw, pkt, cmd)
    return Frame(pkt, cmd, plain[2:]), i + 1  # type: ignore[arg-type]


class StreamDecoder(framing.StreamDecoder):
    """Arbitrary chunks of a byte stream in, ScienceMode4 packets out; never raises on bad
    input (the scan and counters: `protocols.sciencemode_framing.StreamDecoder`)."""

    _parse = staticmethod(_parse)
