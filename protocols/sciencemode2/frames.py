"""ScienceMode2 (HASOMED RehaStim2) framing: CRC-8, byte stuffing, frame encoder, stream decoder.

Pure codec: bytes in, frames out; no IO, threads or clocks. Typed messages live in
`protocols.sciencemode2.messages`, limits and parameter validation in
`protocols.sciencemode2.params`, the shared byte framing in `protocols.sciencemode_framing`;
`from protocols import sciencemode2 as sm2` gives the whole protocol (the package's API).

Wire format (hardware.md):

    F0 | 81 | chk^55 | 81 | len^55 | pkt# | cmd | data... | 0F

- Inside the frame a byte equal to F0, 0F or 81 is sent as `81, b^55` (only these three).
- chk = CRC-8 (poly 0x07, init 0, not reflected, xorout 0) over the *stuffed* pkt#/cmd/data
  bytes; len = the number of those stuffed bytes. Both are always sent as `81, x^55`, so any
  byte value (even F0 or 0F) may legally follow the escape in those two positions: the decoder
  is position-aware there and never resynchronises on them.

The three examples in hardware.md agree with these rules (verified in the tests): Watchdog pkt 5
-> chk 0x5D, len 2; InitAck pkt 0 result 0 -> chk 0x2A, len 3; StopChannelListMode pkt 3 ->
chk 0xD1, len 2. None of them contains a stuffed byte.

Decoder resynchronisation: a candidate frame starts at every raw F0. When a candidate fails
(bad header, bad escape, F0 inside the body, too long, bad length, bad CRC, or more than
60 payload bytes behind a good CRC: vendor Table 5 allows < 61) it is dropped and
counted by reason, and scanning restarts at the byte *after its F0*, so a valid frame hidden in
the rejected bytes (e.g. after a truncated frame) is still found. Candidates are bounded in
length, so the work per input byte is bounded.
"""

from __future__ import annotations

from protocols import sciencemode_framing as framing
from protocols.sciencemode2.payload import Message

MAX_PAYLOAD = 60  # "data (< 61 bytes)", counted before stuffing
# pkt# and cmd plus the payload, each possibly stuffed to two bytes.
MAX_STUFFED_BODY = 2 * (2 + MAX_PAYLOAD)


_CRC_TABLE = framing.crc_table(8, 0x07)


def crc8(data: bytes) -> int:
    """CRC-8, polynomial 0x07, init 0, not reflected, xorout 0 (check value 0xF4)."""
    crc = 0
    for byte in data:
        crc = _CRC_TABLE[crc ^ byte]
    return crc


def encode(packet_number: int, command: int, payload: bytes = b"") -> bytes:
    """One complete frame. Raises ValueError on a number outside 0-255 or a too-long payload."""
    for name, value in (("packet_number", packet_number), ("command", command)):
        if not isinstance(value, int) or not 0 <= value <= 255:
            raise ValueError(f"{name} must be an int in 0-255, got {value!r}")
    payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload is {len(payload)} bytes, the protocol allows {MAX_PAYLOAD}")
    body = framing.stuff(bytes((packet_number, command)) + payload)
    return framing.assemble((crc8(body), len(body)), body)


def encode_message(packet_number: int, message: Message) -> bytes:
    """One frame carrying a typed message (validated when the message was built)."""
    return encode(packet_number, int(message.COMMAND), message.to_payload())


class Frame(framing.Frame):
    """A decoded ScienceMode2 frame: packet number, command and the unstuffed payload."""

    ENCODE = staticmethod(encode)


class StreamDecoder(framing.StreamDecoder):
    """Turns arbitrary chunks of a byte stream into ScienceMode2 frames; never raises on bad
    input (the scan and counters: `protocols.sciencemode_framing.StreamDecoder`)."""

    @staticmethod
    def _parse(buf: bytearray, start: int) -> object:
        """Frame and end index, a Rejected, or INCOMPLETE for the candidate at buf[start]."""
        header = framing.read_header(buf, start, 2)  # checksum, length
        if not isinstance(header, list):
            return header  # Rejected or INCOMPLETE
        checksum, length = header
        i = framing.scan_body(buf, start, start + 5, MAX_STUFFED_BODY)
        if not isinstance(i, int):
            return i  # Rejected or INCOMPLETE
        body = bytes(buf[start + 5 : i])
        raw = bytes(buf[start : i + 1])
        plain = framing.unstuff(body)  # cannot fail: the loop above checked every escape
        pkt = plain[0] if len(plain) > 0 else None
        cmd = plain[1] if len(plain) > 1 else None
        if length != len(body) or len(plain) < 2:
            return framing.Rejected("bad_length", raw, pkt, cmd)
        if crc8(body) != checksum:
            return framing.Rejected("bad_crc", raw, pkt, cmd)
        if len(plain) - 2 > MAX_PAYLOAD:  # Table 5: command data < 61 bytes, even with a good CRC
            return framing.Rejected("too_long", raw, pkt, cmd)
        return Frame(plain[0], plain[1], plain[2:]), i + 1
