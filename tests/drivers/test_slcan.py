"""The emulated SLCAN adapter (drivers/mock/slcan.py) against python-can's slcan interface.

Device behaviour follows the LAWICEL CANUSB manual's ASCII command set: CR = OK, BEL = error;
`Sn` only while closed; `O` only with a bit rate set and the channel closed; `C` only while
open; `t...` answered `z` CR while open, BEL when closed; received frames reach the host only
while the channel is open. The host side is python-can 4.6's can/interfaces/slcan.py.
"""

from __future__ import annotations

import contextlib
import math
import time

import can
import pytest
import serial

from drivers.can_encoder import CanEncoder
from drivers.mock.encoder import EncoderEmulator, unique_channel
from drivers.mock.slcan import FIFO_FRAMES, SlcanAdapter, frame_line, parse_frame

pytestmark = [
    pytest.mark.skipif(not hasattr(__import__("os"), "openpty"), reason="POSIX pty"),
    pytest.mark.rt,  # real clock: the adapter's emulator behind a pty
]


@pytest.fixture
def adapter():
    channel = unique_channel("slcan-test")
    ad = SlcanAdapter(channel)
    ad.start()
    peer = can.Bus(interface="virtual", channel=channel)  # another node on the emulated bus
    yield ad, peer
    peer.shutdown()
    ad.stop()


def _port(path: str) -> serial.Serial:
    return serial.Serial(path, 115200, timeout=5.0)


def _answer(port: serial.Serial, command: bytes) -> bytes:
    port.write(command + b"\r")
    out = bytearray()
    while not out.endswith((b"\r", b"\a")):
        byte = port.read(1)
        assert byte, f"no answer to {command!r}"
        out += byte
    return bytes(out)


def test_python_can_open_sequence_is_answered(adapter):
    ad, _ = adapter
    bus = can.Bus(interface="slcan", channel=ad.path, bitrate=500_000, sleep_after_open=0)
    try:
        # python-can: set_bitrate = C, S6, "" (no data bit rate), O; then __init__ opens again
        deadline = time.monotonic() + 10  # generous: a loaded machine, no timing asserted
        while len(ad.commands) < 5 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert ad.commands[:5] == ["C", "S6", "", "O", "O"]
        assert ad.is_open and ad.bitrate == 500_000
        # the first C (closed) and the second O (already open) are refused, as on a CANUSB
        assert ad.errors == 2
        assert bus.get_version(10.0) == (10, 13)
        assert bus.get_serial_number(10.0) == "FE01"
    finally:
        bus.shutdown()
    # shutdown writes C and returns: the adapter's thread reads it a moment later
    deadline = time.monotonic() + 10
    while ad.commands[-1] != "C" and time.monotonic() < deadline:
        time.sleep(0.005)
    assert ad.commands[-1] == "C" and not ad.is_open


def test_commands_refused_in_the_wrong_state(adapter):
    ad, peer = adapter
    with _port(ad.path) as port:
        assert _answer(port, b"O") == b"\a"  # no bit rate set yet
        assert _answer(port, b"t1230") == b"\a"  # closed: nothing is transmitted
        assert _answer(port, b"S9") == b"\a"  # Lawicel has S0-S8
        assert _answer(port, b"S4") == b"\r" and ad.bitrate == 125_000
        assert _answer(port, b"O") == b"\r"
        assert _answer(port, b"S6") == b"\a"  # bit rate only while closed
        assert _answer(port, b"t1230") == b"z\r"
        assert _answer(port, b"T1ABCDEF12AABB") == b"Z\r"
        assert _answer(port, b"t12") == b"\a"  # malformed
        assert _answer(port, b"t1232AA") == b"\a"  # fewer data bytes than the length says
        assert _answer(port, b"C") == b"\r"
        assert _answer(port, b"C") == b"\a"
        assert _answer(port, b"F") == b"F00\r"
        assert _answer(port, b"Q") == b"\a"
    got = [peer.recv(1.0), peer.recv(1.0)]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [
        (0x123, False, b""),
        (0x1ABCDEF1, True, b"\xaa\xbb"),
    ]


def test_frames_reach_the_host_only_while_open(adapter):
    ad, peer = adapter
    bus = can.Bus(interface="slcan", channel=ad.path, bitrate=500_000, sleep_after_open=0)
    try:
        bus.recv(0.1)  # the open sequence's answers (not frames)
        peer.send(can.Message(arbitration_id=0x181, data=b"\x01\x02\x03\x04", is_extended_id=False))
        msg = None
        deadline = time.monotonic() + 2
        while msg is None and time.monotonic() < deadline:
            msg = bus.recv(0.1)
        assert msg is not None and msg.arbitration_id == 0x181
        assert bytes(msg.data) == b"\x01\x02\x03\x04"
        bus.close()  # "C": the channel closes, the port stays
        time.sleep(0.05)
        peer.send(can.Message(arbitration_id=0x182, data=b"\x05", is_extended_id=False))
        time.sleep(0.1)
        while (late := bus.recv(0.05)) is not None:
            assert late.arbitration_id != 0x182
    finally:
        bus.shutdown()


def test_a_host_that_does_not_read_loses_whole_frames_never_half_lines(adapter):
    ad, peer = adapter
    with _port(ad.path) as port:
        assert _answer(port, b"S6") == b"\r" and _answer(port, b"O") == b"\r"
        n = 2000  # far more than the pty buffer and the adapter's FIFO hold
        for i in range(n):
            peer.send(can.Message(arbitration_id=0x181, data=i.to_bytes(4, "little"),
                                  is_extended_id=False))  # fmt: skip
        deadline = time.monotonic() + 5
        while ad.frames_to_host + ad.frames_dropped < n and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ad.frames_dropped > 0 and ad.flags & 0x09 == 0x09
        port.write(b"C\r")
        time.sleep(0.2)
        lines = port.read(port.in_waiting or 1)
        while more := port.read(4096):
            lines += more
    frames = [line for line in lines.split(b"\r") if line.startswith(b"t")]
    assert len(frames) >= FIFO_FRAMES
    counters = []
    for line in frames:
        msg = parse_frame(line.decode())
        assert msg is not None, line  # every line the host gets is a whole frame
        counters.append(int.from_bytes(msg.data, "little"))
    assert counters == sorted(counters)


def test_frame_lines_round_trip():
    for msg in (
        can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1FFFFFFF, data=b"\x01", is_extended_id=True),
        can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=4, is_extended_id=False),
    ):
        back = parse_frame(frame_line(msg).decode()[:-1])
        assert back is not None
        assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame, back.dlc) == (
            msg.arbitration_id,
            msg.is_extended_id,
            msg.is_remote_frame,
            msg.dlc,
        )
        assert bytes(back.data) == bytes(msg.data)


def test_can_encoder_through_slcan_configures_and_reads_the_emulated_encoder():
    """The real driver on python-can's slcan: SDO both ways (the start sequence), then TPDO1."""
    channel = unique_channel("slcan-enc")
    emulator = EncoderEmulator(channel, 1)
    adapter = SlcanAdapter(channel)
    path = adapter.start()
    sensor = CanEncoder(1, interface="slcan", channel=path, threaded=False)
    try:
        sensor.start(0.01)
        assert emulator.state == "OPERATIONAL" and emulator.period_s == 0.01
        emulator.set_angle(0.75)
        sample = None
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline:
            sample = sensor.latest()
            if sample is not None and math.isclose(sample.angle_rad, 0.75, abs_tol=1e-3):
                break
            time.sleep(0.01)
        assert sample is not None and math.isclose(sample.angle_rad, 0.75, abs_tol=1e-3)
        assert adapter.frames_from_host > 0 and adapter.frames_to_host > 0
        assert sensor.stats.malformed == 0 and sensor.stats.samples > 0
    finally:
        sensor.close()
        adapter.stop()
        emulator.close()


def _started_encoder():
    channel = unique_channel("slcan-enc")
    emulator = EncoderEmulator(channel, 1)
    adapter = SlcanAdapter(channel)
    sensor = CanEncoder(1, interface="slcan", channel=adapter.start(), threaded=False)
    sensor.start(0.01)
    return emulator, adapter, sensor


def _until(condition, timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return False


def test_the_polled_drain_never_reads_an_empty_port():
    """A select or read of an empty tty waits for the kernel's tty worker (n_tty_poll's
    flush_work), 20-100 ms when real-time work starves it: the drain asks the port how much
    arrived (TIOCINQ) and reads only that; python-can's recv used to end every drain with a
    one-byte read of the empty port."""
    emulator, adapter, sensor = _started_encoder()
    port = sensor._bus.serialPortOrig
    reads = []
    real_read = port.read
    port.read = lambda size=1: reads.append((size, port.in_waiting)) or real_read(size)
    try:
        assert _until(lambda: sensor.latest() is not None)
        emulator.dropout(0.3)  # the node goes silent: soon nothing arrives
        assert _until(lambda: sensor.poll() == 0 and port.in_waiting == 0)
        reads.clear()
        for _ in range(20):
            assert sensor.poll() == 0
        assert reads == []  # nothing there, nothing read
        assert _until(lambda: sensor.poll() > 0)  # the node speaks again: read as before
        assert reads and all(waiting > 0 for _, waiting in reads)
    finally:
        port.read = real_read
        sensor.close()
        adapter.stop()
        emulator.close()


def test_an_unplugged_slcan_adapter_is_a_lost_link_in_polled_mode():
    from drivers.errors import CanLinkError

    emulator, adapter, sensor = _started_encoder()
    try:
        assert _until(lambda: sensor.latest() is not None)
        adapter.unplug()  # the USB adapter vanishes: its port hangs up

        def lost() -> bool:
            try:
                sensor.latest()
            except CanLinkError:
                return True
            return False

        assert _until(lost)
        with pytest.raises(CanLinkError):  # on every call from then on
            sensor.latest()
    finally:
        with contextlib.suppress(can.CanError, OSError):  # python-can's "C" to a dead port
            sensor.close()
        adapter.stop()
        emulator.close()


def test_can_encoder_names_an_slcan_port_that_does_not_exist():
    from drivers.errors import CanLinkError

    with pytest.raises(CanLinkError, match="slcan:/dev/nonexistent-slcan"):
        CanEncoder(1, interface="slcan", channel="/dev/nonexistent-slcan", threaded=False)


@pytest.mark.parametrize(
    "line",
    [
        "t 1232AABB",  # a space in the id: int(" 12", 16) takes it
        "t1_22AABB",  # "_" in the id: int("1_2", 16) takes it
        "t12\u0663" + "2AABB",  # an Arabic-Indic digit three in the id
        "t123\u06622AABB",  # a non-ASCII digit as the length
        "t123 AABB",  # a space as the length
        "T0000_12312AABB",
        "t1232AA B",  # data that is not two hex digits per byte
        "t1232+AAB",
        "r12 4",
        "s_1C4",  # BTR0/BTR1
        "M0000_000",
    ],
)
def test_malformed_lines_are_refused_as_the_adapter_does(adapter, line):
    """LAWICEL CANUSB ASCII command set: an id is 3 (t/r) or 8 (T/R) hex characters, the
    length one character 0-8, data two hex characters per byte; anything else is a BEL."""
    ad, _ = adapter
    frame = line[0] in "tTrR"
    if frame:  # an open channel, where a well-formed frame is sent
        assert ad.handle("S6") == b"\r" and ad.handle("O") == b"\r"
        assert parse_frame(line) is None
    errors = ad.errors
    assert ad.handle(line) == b"\a"
    assert ad.errors == errors + 1 and ad.frames_from_host == 0
    if frame:
        assert ad.handle("t1232AABB") == b"z\r" and ad.frames_from_host == 1
