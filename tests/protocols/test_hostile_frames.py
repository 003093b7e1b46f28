"""Hostile input for both ScienceMode framings and their typed decoders (ScienceMode2 v1.24
section 2.2 / 5.2; the ScienceMode4 C library's smpt_packet_internal.c): every damaged frame is
dropped with its own specific reason and never raised, and the valid frame behind it is found.

A damaged frame's first rejection is the candidate that starts at its own F0; later rejections
(of bytes inside it that look like an F0) are allowed, a frame made from its bytes is not."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import sciencemode2 as sm2
from protocols import sciencemode4 as sm4
from protocols import sciencemode_framing as framing
from protocols.sciencemode_framing import ESCAPE, ESCAPED, START, STOP, XOR

# header bytes before the body: sm2 F0 81 chk 81 len; sm4 F0 and four escaped header bytes
HEADER = {sm2: 5, sm4: 9}
LENGTH_BYTE = {sm2: 4, sm4: 4}  # sm4: the length's low byte
CRC_BYTE = {sm2: 2, sm4: 8}  # sm4: the CRC's low byte
PACKETS = {sm2: 256, sm4: 64}
COMMANDS = {sm2: 255, sm4: 1023}
KINDS = ("bad_header", "bad_escape", "truncated", "too_long", "bad_length", "bad_crc")


def _frame(codec: object, data: st.DataObject) -> bytes:
    pkt = data.draw(st.integers(0, PACKETS[codec] - 1))  # type: ignore[index]
    cmd = data.draw(st.integers(0, COMMANDS[codec]))  # type: ignore[index]
    payload = data.draw(st.binary(max_size=40))
    return codec.encode(pkt, cmd, payload)  # type: ignore[attr-defined]


def _damage(codec: object, raw: bytes, kind: str, data: st.DataObject) -> bytes:
    """`raw` damaged the way `kind` names; the damage sits in the candidate at raw[0]."""
    b = bytearray(raw)
    head = HEADER[codec]  # type: ignore[index]
    if kind == "bad_header":  # the escape in front of the first header byte is missing
        b[1] = data.draw(st.integers(0, 255).filter(lambda v: v not in (ESCAPE, START)))
    elif kind == "bad_escape":  # an escape in the body followed by a byte no stuffing makes
        bad = data.draw(st.integers(0, 255).filter(lambda v: v not in ESCAPED | {START}))
        at = data.draw(st.integers(head, len(b) - 1))
        b[at:at] = bytes((ESCAPE, bad))
    elif kind == "truncated":  # cut inside the body: the next frame's F0 comes first
        cut = data.draw(st.integers(head, len(b) - 1))
        del b[cut:]
    elif kind == "too_long":  # no stop byte within the longest body the protocol allows
        del b[-1]
        b += bytes((0x20,)) * 1300
    elif kind == "bad_length":
        i = LENGTH_BYTE[codec]  # type: ignore[index]
        b[i] ^= data.draw(st.integers(1, 0x3F))
    elif kind == "bad_crc":
        i = CRC_BYTE[codec]  # type: ignore[index]
        b[i] ^= data.draw(st.integers(1, 255))
    return bytes(b)


@settings(max_examples=400, deadline=None)
@given(st.sampled_from([sm2, sm4]), st.sampled_from(KINDS), st.data())
def test_each_damaged_frame_has_its_reason_and_the_next_frame_is_found(
    codec: object, kind: str, data: st.DataObject
) -> None:
    bad = _damage(codec, _frame(codec, data), kind, data)
    good = _frame(codec, data)
    rejected: list[object] = []
    decoder = codec.StreamDecoder(on_reject=rejected.append)  # type: ignore[attr-defined]
    chunk = data.draw(st.integers(1, 64))
    stream = bad + good
    frames = [f for i in range(0, len(stream), chunk) for f in decoder.feed(stream[i : i + chunk])]
    assert rejected and rejected[0].reason == kind  # type: ignore[attr-defined]
    assert frames[-1].encode() == good
    assert all(f.encode() in stream for f in frames)
    assert decoder.dropped[kind] >= 1


@pytest.mark.parametrize("extra", [1, 20, 60])
def test_sm2_payload_over_60_bytes_with_a_good_crc_is_too_long(extra: int) -> None:
    """Vendor Table 5: command data < 61 bytes. A frame carrying more (checksum and length
    right) is dropped as too_long with its packet number, not handed on: re-encoding it (the
    emulator's record does) would fail."""
    body = framing.stuff(bytes((7, sm2.Command.START_CHANNEL_LIST_MODE)) + bytes(60 + extra))
    raw = bytes((START, ESCAPE, sm2.crc8(body) ^ XOR, ESCAPE, len(body) ^ XOR)) + body
    rejected: list[framing.Rejected] = []
    decoder = sm2.StreamDecoder(on_reject=rejected.append)
    good = sm2.encode(8, sm2.Command.WATCHDOG)
    assert decoder.feed(raw + bytes((STOP,)) + good) == [sm2.Frame(8, sm2.Command.WATCHDOG)]
    assert (rejected[0].reason, rejected[0].packet_number) == ("too_long", 7)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([sm2, sm4]), st.binary(min_size=1, max_size=3000))
def test_random_bytes_never_raise_and_pending_stays_bounded(codec: object, data: bytes) -> None:
    decoder = codec.StreamDecoder()  # type: ignore[attr-defined]
    for i in range(0, len(data), 97):
        for frame in decoder.feed(data[i : i + 97]):
            assert frame.encode() in data
    limit = 2 * (2 + sm2.MAX_PAYLOAD) + 6 if codec is sm2 else sm4.MAX_PACKET
    assert decoder.pending <= limit


@settings(max_examples=600, deadline=None)
@given(st.sampled_from([sm2, sm4]), st.data(), st.binary(max_size=70))
def test_typed_decoders_raise_only_protocol_errors(
    codec: object, data: st.DataObject, payload: bytes
) -> None:
    """Any payload under any known command: a typed message or a ProtocolError (a ValueError
    naming the command), never IndexError, struct.error or UnicodeDecodeError."""
    command = data.draw(st.sampled_from(sorted(codec.MESSAGE_TYPES)))  # type: ignore[attr-defined]
    frame = codec.Frame(0, command, payload)  # type: ignore[attr-defined]
    try:
        message = codec.decode_message(frame)  # type: ignore[attr-defined]
    except codec.ProtocolError:  # type: ignore[attr-defined]
        return
    assert command == message.COMMAND
