"""ScienceMode2 codec: golden vectors, round trips, validation, stream decoder properties."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from protocols import sciencemode2 as sm2
from protocols import sciencemode_framing as framing

GOLDEN = [
    # (packet, command, payload, frame) from hardware.md
    (5, sm2.Command.WATCHDOG, b"", "F0 81 08 81 57 05 04 0F"),
    (0, sm2.Command.INIT_ACK, b"\x00", "F0 81 7F 81 56 00 02 00 0F"),
    (3, sm2.Command.STOP_CHANNEL_LIST_MODE, b"", "F0 81 84 81 57 03 22 0F"),
]


def test_crc8_check_value() -> None:
    assert sm2.crc8(b"123456789") == 0xF4
    assert sm2.crc8(b"") == 0


@pytest.mark.parametrize(("pkt", "cmd", "payload", "hexframe"), GOLDEN)
def test_golden_vectors_encode_and_decode(
    pkt: int, cmd: int, payload: bytes, hexframe: str
) -> None:
    frame = bytes.fromhex(hexframe)
    assert sm2.encode(pkt, cmd, payload) == frame
    assert sm2.StreamDecoder().feed(frame) == [sm2.Frame(pkt, cmd, payload)]


def test_golden_vectors_as_typed_messages() -> None:
    assert sm2.encode_message(5, sm2.Watchdog()).hex(" ") == "f0 81 08 81 57 05 04 0f"
    assert sm2.encode_message(0, sm2.InitAck(0)).hex(" ") == "f0 81 7f 81 56 00 02 00 0f"
    stop = sm2.encode_message(3, sm2.StopChannelListMode())
    assert stop.hex(" ") == "f0 81 84 81 57 03 22 0f"


def test_stuffing_only_the_three_special_bytes() -> None:
    everything = bytes(range(256))
    stuffed = framing.stuff(everything)
    assert len(stuffed) == 256 + 3
    assert framing.unstuff(stuffed) == everything
    assert framing.stuff(b"\xf0\x0f\x81\x55") == b"\x81\xa5\x81\x5a\x81\xd4\x55"


def test_crc_and_length_are_over_the_stuffed_body() -> None:
    frame = sm2.encode(0xF0, 0x20, b"\x00\x00\xc8\x0f")
    body = frame[5:-1]
    assert body == b"\x81\xa5\x20\x00\x00\xc8\x81\x5a"
    assert frame[2] ^ 0x55 == sm2.crc8(body)
    assert frame[4] ^ 0x55 == len(body) == 8
    assert sm2.StreamDecoder().feed(frame) == [sm2.Frame(0xF0, 0x20, b"\x00\x00\xc8\x0f")]


def _with_checksum(value: int) -> bytes:
    for pkt in range(256):
        for cmd in range(256):
            frame = sm2.encode(pkt, cmd)
            if frame[2] == value ^ 0x55:
                return frame
    raise AssertionError("no such frame")  # pragma: no cover


@pytest.mark.parametrize("checksum", [0xA5, 0x5A, 0xD4])
def test_raw_special_byte_after_checksum_escape_is_decoded(checksum: int) -> None:
    # chk A5 is sent as 81 F0: a raw F0 inside the frame that must not resynchronise.
    frame = _with_checksum(checksum)
    assert frame[2] == checksum ^ 0x55 and frame[2] in (0xF0, 0x0F, 0x81)
    decoder = sm2.StreamDecoder()
    got = [f for i in range(len(frame)) for f in decoder.feed(frame[i : i + 1])]
    assert len(got) == 1 and got[0].encode() == frame
    assert sum(decoder.dropped.values()) == 0


def test_bad_crc_and_length_are_dropped_and_counted() -> None:
    good = sm2.encode(7, 32, b"\x00\x00\x64\x0a")
    bad_crc = bytearray(good)
    bad_crc[2] ^= 0x01
    bad_len = bytearray(good)
    bad_len[4] ^= 0x01
    rejected: list[framing.Rejected] = []
    decoder = sm2.StreamDecoder(on_reject=rejected.append)
    frames = decoder.feed(bytes(bad_crc) + bytes(bad_len) + good)
    assert frames == [sm2.Frame(7, 32, b"\x00\x00\x64\x0a")]
    assert decoder.dropped["bad_crc"] == 1 and decoder.dropped["bad_length"] == 1
    assert [(r.reason, r.packet_number, r.command) for r in rejected] == [
        ("bad_crc", 7, 32),
        ("bad_length", 7, 32),
    ]


def test_truncated_frame_then_valid_frame() -> None:
    good = sm2.encode(1, 4)
    decoder = sm2.StreamDecoder()
    assert decoder.feed(good[:6] + good) == [sm2.Frame(1, 4)]
    assert decoder.dropped["truncated"] == 1


def test_bad_escape_and_overlong_candidates_are_dropped() -> None:
    decoder = sm2.StreamDecoder()
    assert decoder.feed(b"\xf0\x81\x00\x81\x00\x81\x00\x0f") == []
    assert decoder.dropped["bad_escape"] == 1
    assert decoder.feed(b"\xf0\x81\x00\x81\x00" + b"\x01" * 300) == []
    assert decoder.dropped["too_long"] == 1
    assert decoder.pending < 200  # a stream without a stop byte does not grow the buffer


def test_encode_rejects_bad_numbers_and_long_payloads() -> None:
    with pytest.raises(ValueError, match="packet_number"):
        sm2.encode(256, 4)
    with pytest.raises(ValueError, match="command"):
        sm2.encode(0, -1)
    with pytest.raises(ValueError, match="payload"):
        sm2.encode(0, 32, bytes(61))
    sm2.encode(0, 32, bytes([0xF0] * 60))  # the longest payload, fully stuffed


ALL_MESSAGES = [
    sm2.Init(1),
    sm2.InitAck(0),
    sm2.InitAck(-5),
    sm2.UnknownCommand(77),
    sm2.Watchdog(),
    sm2.GetStimulationMode(),
    sm2.GetStimulationModeAck(0, 2),
    sm2.GetStimulationModeAck(-8),
    sm2.InitChannelListMode((1, 3, 8), 38, 2, (3,), 20, 0),
    sm2.InitChannelListModeAck(-2),
    sm2.StartChannelListMode((sm2.ChannelPulse(500, 130, 2), sm2.ChannelPulse(0, 0, 0))),
    sm2.StartChannelListModeAck(-3),
    sm2.StopChannelListMode(),
    sm2.StopChannelListModeAck(0),
    sm2.SinglePulse(8, 20, 1),
    sm2.SinglePulseAck(-8),
    sm2.StimulationError(-1),
]


def test_every_command_has_a_round_trip_case() -> None:
    assert {type(m) for m in ALL_MESSAGES} == set(sm2.MESSAGE_TYPES.values())


@pytest.mark.parametrize("message", ALL_MESSAGES, ids=lambda m: type(m).__name__)
def test_message_round_trip(message: object) -> None:
    raw = sm2.encode_message(42, message)  # type: ignore[arg-type]
    (frame,) = sm2.StreamDecoder().feed(raw)
    assert frame.packet_number == 42
    assert frame.command == message.COMMAND  # type: ignore[attr-defined]
    assert sm2.decode_message(frame) == message


def test_payload_layouts() -> None:
    init = sm2.InitChannelListMode((1, 2, 8), 300, 7, (2,), 13, 0)
    assert init.to_payload() == bytes([7, 0b1000_0011, 0b10, 13, 0x01, 0x2C, 0])  # 300 MSB first
    start = sm2.StartChannelListMode((sm2.ChannelPulse(300, 25, 1), sm2.ChannelPulse(20, 0)))
    assert start.to_payload() == bytes([1, 0x01, 0x2C, 25, 0, 0, 20, 0])
    assert sm2.SinglePulse(1, 256, 9).to_payload() == bytes([0, 1, 0, 9])  # channel 1 -> 0
    assert sm2.StimulationError(-3).to_payload() == b"\xfd"
    # vendor 4.2: "if Result != 0, then byte 8 = stop byte": no mode byte after a refusal
    assert sm2.GetStimulationModeAck(-1, 0).to_payload() == b"\xff"
    assert sm2.GetStimulationModeAck(0, 1).to_payload() == b"\x00\x01"


@pytest.mark.parametrize(
    ("build", "parameter"),
    [
        (lambda: sm2.ChannelPulse(19, 10), "pulse_width_us"),
        (lambda: sm2.ChannelPulse(1, 10), "pulse_width_us"),
        (lambda: sm2.ChannelPulse(501, 10), "pulse_width_us"),
        (lambda: sm2.ChannelPulse(100, 131), "current_mA"),
        (lambda: sm2.ChannelPulse(100, -1), "current_mA"),
        (lambda: sm2.ChannelPulse(100, 10, 3), "mode"),
        (lambda: sm2.ChannelPulse(100.0, 10), "pulse_width_us"),
        (lambda: sm2.SinglePulse(0, 100, 10), "channel"),
        (lambda: sm2.SinglePulse(9, 100, 10), "channel"),
        (lambda: sm2.InitChannelListMode((0,), 38), "channels entry"),
        (lambda: sm2.InitChannelListMode((9,), 38), "channels entry"),
        (lambda: sm2.InitChannelListMode((1, 1), 38), "channels"),
        (lambda: sm2.InitChannelListMode((), 38), "channels"),
        (lambda: sm2.InitChannelListMode((1,), 13), "main_time_code"),
        (lambda: sm2.InitChannelListMode((1,), 2049), "main_time_code"),
        (lambda: sm2.InitChannelListMode((1,), 38, 8), "low_frequency_factor"),
        (lambda: sm2.InitChannelListMode((1,), 38, 0, (2,)), "low_frequency_channels"),
        (lambda: sm2.InitChannelListMode((1,), 38, group_time_code=12), "group_time_code"),
        (lambda: sm2.StartChannelListMode(()), "pulses"),
        # Table 2: channel execution 1 "as fast as possible" is "not yet implemented"
        (lambda: sm2.InitChannelListMode((1,), 38, channel_execution=1), "channel_execution"),
        (lambda: sm2.main_time_code_for_frequency(0.5), "frequency_hz"),
        (lambda: sm2.main_time_code_for_frequency(51), "frequency_hz"),
        (lambda: sm2.main_time_code_for_frequency(True), "frequency_hz"),
        (lambda: sm2.frequency_for_main_time_code(0), "main_time_code"),
    ],
)
def test_parameter_validation_names_the_parameter(build: object, parameter: str) -> None:
    with pytest.raises(sm2.ParameterError) as info:
        build()  # type: ignore[operator]
    assert info.value.parameter == parameter
    assert parameter in str(info.value)
    assert isinstance(info.value, ValueError)


def test_edges_that_are_allowed() -> None:
    sm2.ChannelPulse(0, 0)
    sm2.ChannelPulse(20, 130)
    sm2.ChannelPulse(500, 0)
    sm2.InitChannelListMode((1,), 0)  # one-shot
    sm2.InitChannelListMode((1,), 14)  # t1 = 8 ms
    sm2.InitChannelListMode((1,), 2048)


def test_frequency_helpers() -> None:
    assert sm2.main_time_code_for_frequency(50) == 38  # 20 ms = 38 * 0.5 + 1
    assert sm2.main_time_code_for_frequency(1) == 1998
    assert sm2.main_time_code_for_frequency(40) == 48
    assert sm2.frequency_for_main_time_code(38) == pytest.approx(50.0)
    for hz in (1, 2.5, 7, 20, 33, 40, 50):
        actual = sm2.frequency_for_main_time_code(sm2.main_time_code_for_frequency(hz))
        assert abs(1000 / actual - 1000 / hz) <= 0.25  # within half a 0.5 ms grid step


@pytest.mark.parametrize(
    ("command", "payload"),
    [
        (sm2.Command.WATCHDOG, b"\x00"),
        (sm2.Command.INIT_ACK, b""),
        (sm2.Command.INIT_CHANNEL_LIST_MODE, bytes(6)),
        (sm2.Command.INIT_CHANNEL_LIST_MODE, bytes([0, 1, 0, 13, 0, 5, 0])),  # t1 too short
        (sm2.Command.START_CHANNEL_LIST_MODE, bytes(5)),
        (sm2.Command.START_CHANNEL_LIST_MODE, bytes([0, 0x01, 0xF5, 10])),  # 501 us
        (sm2.Command.START_CHANNEL_LIST_MODE, bytes([0, 0, 10, 10])),  # 10 us
        (sm2.Command.SINGLE_PULSE, bytes([8, 0, 100, 10])),  # channel 9
        (sm2.Command.GET_STIMULATION_MODE_ACK, b"\x00\x03"),
    ],
)
def test_decode_message_rejects_malformed_payloads(command: int, payload: bytes) -> None:
    with pytest.raises(sm2.MalformedPayload) as info:
        sm2.decode_message(sm2.Frame(0, command, payload))
    assert info.value.command == command


def test_decode_message_rejects_unknown_commands() -> None:
    with pytest.raises(sm2.UnsupportedCommand):
        sm2.decode_message(sm2.Frame(0, 50, b""))


# ---- stream decoder properties --------------------------------------------------------------

frames_st = st.builds(
    sm2.Frame,
    st.integers(0, 255),
    st.integers(0, 255),
    st.binary(max_size=sm2.MAX_PAYLOAD),
)


def _contains_valid_frame(data: bytes) -> bool:
    """Independent check (no StreamDecoder): does any F0..0F slice re-encode to itself?"""
    for i, b in enumerate(data):
        if b != 0xF0:
            continue
        for j in range(i + 6, len(data)):
            if data[j] != 0x0F:
                continue
            candidate = data[i : j + 1]
            try:
                plain = framing.unstuff(candidate[5:-1])
            except ValueError:
                continue
            fits = len(plain) >= 2 and len(plain) - 2 <= sm2.MAX_PAYLOAD
            if fits and sm2.encode(plain[0], plain[1], plain[2:]) == candidate:
                return True
    return False


# Garbage ends with a stop byte, so no candidate frame begun inside it can reach into the next
# valid frame: that frame's raw F0 cannot be a body byte, and 0F ends any body.
_special = st.sampled_from([0xF0, 0x0F, 0x81, 0x55, 0xA5, 0x5A, 0xD4, 0x00, 0x20])
_noise = st.lists(st.one_of(_special, st.integers(0, 255)), max_size=40).map(bytes)
_truncated = st.tuples(frames_st, st.integers(1, 200)).map(lambda t: t[0].encode()[: t[1] % 20])
garbage_st = st.lists(st.one_of(_noise, _truncated), max_size=3).map(
    lambda parts: b"".join(parts) + b"\x0f" if parts else b""
)


def _split(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(garbage_st, frames_st), max_size=8),
    garbage_st,
    st.lists(st.integers(0, 10_000), max_size=20),
)
def test_decoder_yields_exactly_the_valid_frames_in_order(
    items: list[tuple[bytes, sm2.Frame]], tail: bytes, cuts: list[int]
) -> None:
    for garbage, _ in items:
        assume(not _contains_valid_frame(garbage))
    assume(not _contains_valid_frame(tail))
    stream = b"".join(g + f.encode() for g, f in items) + tail
    decoder = sm2.StreamDecoder()
    got = [frame for chunk in _split(stream, cuts) for frame in decoder.feed(chunk)]
    assert got == [f for _, f in items]
    assert decoder.frames == len(items)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.lists(st.integers(0, 10_000), max_size=20))
def test_decoder_never_raises_and_never_yields_a_bad_frame(data: bytes, cuts: list[int]) -> None:
    decoder = sm2.StreamDecoder()
    for chunk in _split(data, cuts):
        for frame in decoder.feed(chunk):
            # every yielded frame is exactly present in the input with a correct CRC and length
            assert frame.encode() in data


@settings(max_examples=200, deadline=None)
@given(frames_st, st.integers(0, 1000), st.integers(0, 7))
def test_a_flipped_bit_never_yields_a_different_frame(
    frame: sm2.Frame, index: int, bit: int
) -> None:
    raw = bytearray(frame.encode())
    raw[index % len(raw)] ^= 1 << bit
    got = sm2.StreamDecoder().feed(bytes(raw))
    # CRC-8 (poly 0x07) detects every single-bit error, and header/framing bytes are checked:
    # the damaged frame is never accepted (only a frame genuinely present in the bytes could be).
    assert frame not in got
    assert all(f.encode() in bytes(raw) for f in got)


# ---- vendor section 4.2: an answer with a non-zero result carries nothing after the result ----
@pytest.mark.parametrize("result", [-1, -8])
def test_get_stimulation_mode_refusal_decodes_as_a_nack_not_a_bad_frame(result: int) -> None:
    """Vendor 4.2 GetStimulationModeAck: "if Result != 0, then byte 8 = stop byte"."""
    raw = sm2.encode(9, sm2.Command.GET_STIMULATION_MODE_ACK, bytes((result & 0xFF,)))
    (frame,) = sm2.StreamDecoder().feed(raw)
    ack = sm2.decode_message(frame)
    assert isinstance(ack, sm2.GetStimulationModeAck)
    assert (ack.ok, ack.result, ack.mode) == (False, result, None)


def test_get_stimulation_mode_success_needs_its_mode_byte() -> None:
    frame = sm2.Frame(1, sm2.Command.GET_STIMULATION_MODE_ACK, b"\x00")
    with pytest.raises(sm2.MalformedPayload):
        sm2.decode_message(frame)
    frame = sm2.Frame(1, sm2.Command.GET_STIMULATION_MODE_ACK, b"\xf8\x00")
    with pytest.raises(sm2.MalformedPayload):  # a refusal followed by data is not the vendor's
        sm2.decode_message(frame)


@pytest.mark.parametrize("ack", [c for c in sm2.COMMAND_FOR_ACK], ids=lambda c: sm2.Command(c).name)
@pytest.mark.parametrize("result", [-1, -2, -3, -8])
def test_every_answer_type_decodes_a_refusal(ack: int, result: int) -> None:
    """Vendor 4.1-4.3: every Ack is [echo packet number, command, result, stop byte] when the
    result is an error; each decodes to a message whose `ok` is False."""
    message = sm2.decode_message(sm2.Frame(3, ack, bytes((result & 0xFF,))))
    assert message.ok is False  # type: ignore[attr-defined]
    assert message.result == result  # type: ignore[attr-defined]


# ---- Table 2: t1 >= nPgr * t2 ----
def test_group_timing_table_2() -> None:
    """Table 2: "t1 >= nPgr * t2", nPgr = 1, 2, 3 for single, doublet, triplet."""
    t1_40 = 78  # t1 = 78 * 0.5 + 1 = 40 ms
    t2_16 = 29  # t2 = 29 * 0.5 + 1.5 = 16 ms
    sm2.check_group_timing(t1_40, t2_16, [0, 1])  # 40 >= 2 x 16
    with pytest.raises(sm2.ParameterError, match="3 x t2 = 48 ms"):
        sm2.check_group_timing(t1_40, t2_16, [0, 2])  # 40 < 3 x 16
    sm2.check_group_timing(t1_40, 13, [2])  # 40 >= 3 x 8
    with pytest.raises(sm2.ParameterError):
        sm2.check_group_timing(14, 13, [1])  # t1 = 8 ms < 2 x 8 ms
    sm2.check_group_timing(0, 255, [2])  # one-shot: no t1
