"""ScienceMode4 codec: golden packets traced by hand through the vendor C library's framing
(ScienceMode4_c_library smpt_packet_internal.c: smpt_build_packet, smpt_insert_header,
smpt_compute_checksum; smpt_ml_packet_utils.c and smpt_ll_packet_client.c for Ml_Update),
round trips of every message, and the stream decoder's properties."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import sciencemode4 as sm4
from protocols import sciencemode_framing as framing


def vendor_checksum(stuffed_body: bytes) -> int:
    """smpt_compute_checksum as the library runs it: a CCITT table (built bitwise here) and a
    uint32 accumulator that is never masked; only its low 16 bits reach the header."""
    table = []
    for v in range(256):
        c = v << 8
        for _ in range(8):
            c = (c << 1) ^ 0x1021 if c & 0x8000 else c << 1
        table.append(c & 0xFFFF)
    crc = 0
    for b in stuffed_body:
        crc = table[(b ^ (crc >> 8)) & 0xFF] ^ (crc << 8)  # uint32 in C: bits above 16 kept
        crc &= 0xFFFFFFFF
    return crc & 0xFFFF


def test_crc16_is_xmodem() -> None:
    assert sm4.crc16(b"123456789") == 0x31C3
    assert sm4.crc16(b"") == 0
    for data in (b"\x14\x22", bytes(range(256)), b"\xf0\x81\x0f" * 7):
        assert sm4.crc16(data) == vendor_checksum(data)


# Ml_Stop, packet 5: command word (5 << 2) | 0 = 0x14, 0x22 (34); length 1 + 8 + 2 + 1 = 12;
# checksum over 14 22 through the library's table: table[0x14] = 0x52B5, then
# table[0x22 ^ 0x52] = table[0x70] = 0x7E97, ^ (0x52B5 << 8) -> low 16 bits 0xCB97.
GOLDEN = [
    (5, sm4.MlStop(), "f0 81 55 81 59 81 9e 81 c2 14 22 0f"),
    # Ml_Init, packet 60: the first command byte is (60 << 2) = F0, sent stuffed as 81 A5;
    # length 9 + 4 + 1 = 14 (the stuffed bytes count).
    (60, sm4.MlInit(True), "f0 81 55 81 5b 81 98 81 e8 81 a5 1e 01 0f"),
    (1, sm4.MlGetCurrentData(), "f0 81 55 81 58 81 03 81 33 04 24 04 0f"),
    (0, sm4.GetDeviceId(), "f0 81 55 81 59 81 23 81 82 00 34 0f"),
]


@pytest.mark.parametrize(("pkt", "message", "hexbytes"), GOLDEN)
def test_golden_packets(pkt: int, message: object, hexbytes: str) -> None:
    raw = bytes.fromhex(hexbytes)
    assert sm4.encode_message(pkt, message) == raw  # type: ignore[arg-type]
    body = raw[9:-1]
    assert raw[0] == 0xF0 and raw[-1] == 0x0F and raw[1:9:2] == b"\x81" * 4
    assert ((raw[2] ^ 0x55) << 8 | (raw[4] ^ 0x55)) == len(raw)  # the whole stuffed packet
    assert ((raw[6] ^ 0x55) << 8 | (raw[8] ^ 0x55)) == vendor_checksum(body)
    (frame,) = sm4.StreamDecoder().feed(raw)
    assert (frame.packet_number, sm4.decode_message(frame)) == (pkt, message)


def test_ml_update_layout_follows_the_mid_level() -> None:
    """One channel, 40 ms period, a biphasic 200 us / 30 mA pulse: enable byte, (points-1)<<4
    | ramp, period code 80 << 1 as two bytes, then each point: time 12 bits, current code
    (mA * 2 + 300) 10 bits, interpolation 2 bits (smpt_insert_ll_point)."""
    update = sm4.MlUpdate(((1, sm4.ChannelConfig(40.0, sm4.biphasic(200, 30))),))
    assert update.to_payload() == bytes.fromhex("01 10 00 a0 0c 85 a0 00 0c 83 c0 00")
    two = sm4.MlUpdate(
        ((3, sm4.ChannelConfig(20.5, sm4.biphasic(500, 12.5), ramp=3)),
         (8, sm4.ChannelConfig(1000.25, (sm4.Point(100, 0),), double_period_accuracy=True)))
    )  # fmt: skip
    raw = two.to_payload()
    assert raw[0] == 0b1000_0100 and raw[1] == 0x13
    assert ((raw[2] << 8 | (raw[3] & 0xFE)) >> 1) == 41 and raw[3] & 1 == 0
    assert sm4.MlUpdate.from_payload(raw) == two


def test_current_data_answer_layout() -> None:
    ack = sm4.MlGetCurrentDataAck(0, 4, (True,) + (False,) * 7, (1, 0, 0, 3, 0, 0, 0, 2))
    assert ack.to_payload() == bytes.fromhex("00 04 01 01 30 00 20")  # states as nibbles
    assert ack.faults() == {1: 1, 4: 3, 8: 2}
    short = sm4.MlGetCurrentDataAck.from_payload(bytes.fromhex("00 02 13"))
    assert short.stimulating and short.faults() == {1: 1, 2: 1}
    assert sm4.MlGetCurrentDataAck.from_payload(b"\x07") == sm4.MlGetCurrentDataAck(7)


MESSAGES = [
    sm4.MlInit(False),
    sm4.MlInitAck(0),
    sm4.MlUpdate(),
    sm4.MlUpdate(((2, sm4.ChannelConfig(0.5, (sm4.Point(10, -150), sm4.Point(0, 0)))),)),
    sm4.MlUpdateAck(7),
    sm4.MlStop(),
    sm4.MlStopAck(0),
    sm4.MlGetCurrentData(2),
    sm4.MlGetCurrentDataAck(0, 4, (False, True) * 4, (0, 1, 2, 3) * 2),
    sm4.GetDeviceId(),
    sm4.GetDeviceIdAck(0, "ABC1234567"),
    sm4.GetDeviceIdAck(2),
    sm4.GetVersionMain(),
    sm4.GetVersionMainAck(0, (1, 2, 3), (4, 0, 5)),
    sm4.GeneralError(8),
    sm4.UnknownCmd(11),
]


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: type(m).__name__)
def test_every_message_round_trips(message: object) -> None:
    for pkt in (0, 21, 63):
        (frame,) = sm4.StreamDecoder().feed(sm4.encode_message(pkt, message))  # type: ignore[arg-type]
        assert frame.packet_number == pkt and sm4.decode_message(frame) == message


@pytest.mark.parametrize(
    "build",
    [
        lambda: sm4.Point(5, 10),  # 1-9 us: the device would raise it to 10
        lambda: sm4.Point(4096, 10),
        lambda: sm4.Point(100, 150.5),
        lambda: sm4.Point(100, 10.25),  # 0.5 mA steps
        lambda: sm4.ChannelConfig(0.25, (sm4.Point(10, 1),)),
        lambda: sm4.ChannelConfig(40, ()),
        lambda: sm4.ChannelConfig(40, (sm4.Point(10, 1),) * 17),
        lambda: sm4.ChannelConfig(40, (sm4.Point(10, 1),), ramp=16),
        lambda: sm4.MlUpdate(((9, sm4.ChannelConfig(40, (sm4.Point(10, 1),))),)),
        lambda: sm4.MlUpdate(((1, sm4.ChannelConfig(1, sm4.biphasic(500, 10))),)),  # load
        lambda: sm4.GetDeviceIdAck(0, "ELEVEN-CHAR"),
    ],
)
def test_values_the_device_cannot_take_are_refused(build) -> None:
    with pytest.raises(sm4.ParameterError):
        build()


def test_encode_refuses_bad_numbers() -> None:
    for pkt, cmd in ((64, 30), (-1, 30), (0, 1024)):
        with pytest.raises(ValueError):
            sm4.encode(pkt, cmd)
    with pytest.raises(ValueError, match="1200"):
        sm4.encode(0, 30, b"\xf0" * 600)


def test_command_bits_above_eight_ride_in_the_first_byte() -> None:
    raw = sm4.encode(7, 0x3FF)
    (frame,) = sm4.StreamDecoder().feed(raw)
    assert (frame.packet_number, frame.command) == (7, 1023)
    assert raw[9] == (7 << 2) | 0x03


def test_header_bytes_that_look_special_do_not_resync() -> None:
    """Any value may follow an 81 in the header: find a packet whose checksum bytes, once
    escaped, are F0 or 0F, and check it decodes from inside a garbage stream."""
    found = None
    for pkt in range(64):
        for payload in range(256):
            raw = sm4.encode(pkt, 30, bytes((payload,)))
            if {raw[6], raw[8]} & {0xF0, 0x0F}:
                found = raw
                break
        if found:
            break
    assert found is not None
    decoder = sm4.StreamDecoder()
    frames = decoder.feed(b"\x0f\xf0\x81garbage" + found + b"\xf0")
    assert [f.encode() for f in frames] == [found]


def test_bad_crc_and_length_are_reported_with_their_packet_number() -> None:
    rejected: list[framing.Rejected] = []
    decoder = sm4.StreamDecoder(on_reject=rejected.append)
    raw = bytearray(sm4.encode_message(9, sm4.MlGetCurrentData()))
    raw[-2] ^= 0x01  # payload changed: checksum mismatch
    assert decoder.feed(bytes(raw)) == []
    assert rejected[-1].reason == "bad_crc" and rejected[-1].packet_number == 9
    assert rejected[-1].command == 36
    raw = bytearray(sm4.encode_message(9, sm4.MlStop()))
    raw[4] ^= 0x01
    assert decoder.feed(bytes(raw)) == [] and rejected[-1].reason == "bad_length"


# ---- stream decoder properties (as for ScienceMode2) -----------------------------------------
messages_st = st.sampled_from(MESSAGES)
frames_st = st.lists(st.tuples(st.integers(0, 63), messages_st), min_size=1, max_size=8)


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


@settings(max_examples=300, deadline=None)
@given(frames_st, st.lists(st.integers(0, 10_000), max_size=20))
def test_any_chunking_gives_the_same_packets(frames, cuts) -> None:
    stream = b"".join(sm4.encode_message(p, m) for p, m in frames)
    decoder = sm4.StreamDecoder()
    out = [f for chunk in _chunks(stream, cuts) for f in decoder.feed(chunk)]
    assert [(f.packet_number, sm4.decode_message(f)) for f in out] == frames
    assert decoder.pending == 0 and decoder.garbage_bytes == 0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.lists(st.integers(0, 10_000), max_size=20))
def test_garbage_never_raises(garbage, cuts) -> None:
    decoder = sm4.StreamDecoder()
    for chunk in _chunks(garbage, cuts):
        for frame in decoder.feed(chunk):
            assert 0 <= frame.packet_number < 64 and 0 <= frame.command <= 1023
    assert decoder.pending <= sm4.MAX_PACKET


@settings(max_examples=200, deadline=None)
@given(frames_st, st.binary(max_size=60), st.integers(0, 40))
def test_resynchronises_after_garbage_and_a_truncated_packet(frames, garbage, cut) -> None:
    good = b"".join(sm4.encode_message(p, m) for p, m in frames)
    broken = sm4.encode_message(3, sm4.MlStop())[: cut % 11 + 1]
    # garbage without F0 and 81 cannot start or swallow a packet; a truncated one must not
    # hide the packets that follow it
    clean = bytes(b for b in garbage if b not in (0xF0, 0x81))
    decoder = sm4.StreamDecoder()
    out = decoder.feed(clean + broken + good)
    assert [(f.packet_number, sm4.decode_message(f)) for f in out] == frames
