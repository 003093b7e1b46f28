"""The CANopen encoder driver and its emulator under hostile CAN frames: wrong DLC, wrong and
extended identifiers, FD frames, remote and error frames (CiA 301: services use 11-bit
identifiers, an SDO frame has 8 data bytes, an EMCY 8, a heartbeat 1; hardware.md for the
COB-IDs). Invariant: never an exception out of frame handling, a sample only from a well-formed
TPDO1, every other frame counted once by kind."""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterator

import can
import canopen
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.base import ManualClock
from drivers.can_encoder import CanEncoder
from drivers.can_encoder.reception import Cia301Listener, is_cia301_frame
from drivers.errors import EncoderInternalError, EncoderNotResponding, SensorFault
from drivers.mock.encoder import EncoderEmulator, unique_channel
from protocols import cia406

NODE = 5
TPDO, HEARTBEAT, EMCY, SDO_TX, SDO_RX = 0x185, 0x705, 0x85, 0x585, 0x605


@pytest.fixture
def rig() -> Iterator[tuple[EncoderEmulator, CanEncoder, list[SensorFault], str]]:
    channel = unique_channel("hostile-can")
    clock = ManualClock()
    emulator = EncoderEmulator(channel, NODE, clock=clock)
    faults: list[SensorFault] = []
    encoder = CanEncoder(
        NODE, interface="virtual", channel=channel, clock=clock, threaded=False,
        on_fault=faults.append,
    )  # fmt: skip
    encoder.start(0.01)
    yield emulator, encoder, faults, channel
    encoder.close()
    emulator.close()


_ids = st.one_of(
    st.sampled_from([TPDO, HEARTBEAT, EMCY, SDO_TX, SDO_RX, 0x000, 0x080, 0x181, 0x701]),
    st.integers(0, 0x7FF),
)
frames_st = st.builds(
    lambda cob, data, ext, rtr, err, fd: can.Message(
        arbitration_id=cob if not ext else cob | 0x1000_0000 * (cob & 1),
        data=b"" if rtr or err else data,
        is_extended_id=ext,
        is_remote_frame=rtr and not err,
        is_error_frame=err,
        is_fd=fd and not (rtr or err),
        dlc=len(data) if not (rtr or err) else 4,
    ),
    _ids,
    st.binary(max_size=8) | st.binary(min_size=9, max_size=64),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
)


GOOD = [  # frames of each well-formed kind, mixed into the random ones
    can.Message(arbitration_id=TPDO, data=bytes((1, 2, 0, 0)), is_extended_id=False),
    can.Message(arbitration_id=HEARTBEAT, data=b"\x05", is_extended_id=False),
    can.Message(arbitration_id=EMCY, data=bytes(8), is_extended_id=False),
    can.Message(arbitration_id=EMCY, data=b"\x10\x50" + bytes(6), is_extended_id=False),
]


def _well_formed_tpdo(msg: can.Message, total_range: int) -> bool:
    ours = is_cia301_frame(msg) and msg.arbitration_id == TPDO and len(msg.data) == 4
    return ours and cia406.decode_tpdo1(msg.data) < total_range


@settings(
    max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(frames_st | st.sampled_from(GOOD), min_size=1, max_size=20))
def test_no_frame_raises_and_only_a_good_tpdo_makes_a_sample(rig, frames: list) -> None:
    emulator, encoder, faults, _ = rig
    for msg in frames:
        before = encoder.stats.samples
        encoder._on_frame(msg)  # as the receive path calls it
        assert encoder.stats.samples == before + _well_formed_tpdo(msg, emulator.total_range)
    assert not [f for f in faults if isinstance(f, EncoderInternalError)]
    s = encoder.stats
    kinds = (s.samples, s.malformed, s.error_frames, s.remote_frames, s.other, s.emergencies)
    assert sum(kinds) + s.heartbeats == s.frames  # each frame counted once, by kind


def test_an_extended_frame_on_an_sdo_number_never_reaches_canopen() -> None:
    """CiA 301 services are 11-bit: a 29-bit frame 0x585 is not node 5's SDO answer."""
    seen: list[int] = []
    network = canopen.Network()
    network.subscribe(SDO_TX, lambda cob, data, ts: seen.append(cob))
    dropped: list[can.Message] = []
    listener = Cia301Listener(network, sdo_ids=(SDO_TX,), on_dropped=dropped.append)
    base = {"is_extended_id": False}  # python-can's default is a 29-bit frame
    listener.on_message_received(can.Message(arbitration_id=SDO_TX, data=bytes(8), **base))
    listener.on_message_received(
        can.Message(arbitration_id=SDO_TX, data=bytes(8), is_extended_id=True)
    )
    listener.on_message_received(can.Message(arbitration_id=SDO_TX, data=bytes(3), **base))
    assert seen == [SDO_TX] and len(dropped) == 2


def test_a_short_sdo_answer_during_start_is_a_sensor_fault_not_struct_error() -> None:
    """A node answering SDO with 3 bytes: canopen's client would raise struct.error in the
    start sequence; the frames are held back and the start fails as a SensorFault."""
    channel = unique_channel("short-sdo")
    node_side = can.Bus(interface="virtual", channel=channel)

    class ShortAnswers(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            if msg.arbitration_id == SDO_RX:
                node_side.send(can.Message(arbitration_id=SDO_TX, data=b"\x43\x00\x10",
                                           is_extended_id=False))  # fmt: skip

    notifier = can.Notifier(node_side, [ShortAnswers()], 0.01)
    encoder = CanEncoder(
        NODE, interface="virtual", channel=channel, clock=ManualClock(), threaded=False,
        sdo_timeout_s=0.05,
    )  # fmt: skip
    try:
        with pytest.raises(EncoderNotResponding):
            encoder.start(0.01)
        assert encoder.stats.malformed >= 1
    finally:
        encoder.close()
        notifier.stop()
        node_side.shutdown()


def test_malformed_sdo_answers_canopen_cannot_parse_are_config_errors() -> None:
    from drivers.can_encoder.setup import _sdo
    from drivers.errors import EncoderConfigError

    def bad() -> int:
        raise struct.error("unpack requires a buffer of 4 bytes")

    with pytest.raises(EncoderConfigError, match="malformed SDO answer"):
        _sdo(NODE, bad, "0x6001")


def test_the_emulator_ignores_extended_and_short_sdo_requests(rig) -> None:
    """The emulated node is a CiA 301 node too: it answers an 8-byte base-format SDO request
    only (a real node's CAN controller and SDO server drop the rest)."""
    emulator, _, _, channel = rig
    probe = can.Bus(interface="virtual", channel=channel)
    upload = bytes((0x40, 0x01, 0x60, 0x00, 0, 0, 0, 0))  # read 0x6001
    try:
        probe.send(can.Message(arbitration_id=SDO_RX, data=upload, is_extended_id=True))
        probe.send(can.Message(arbitration_id=SDO_RX, data=upload[:4], is_extended_id=False))
        probe.send(can.Message(arbitration_id=SDO_RX, data=upload, is_extended_id=False))
        answers = []
        while (got := probe.recv(timeout=0.3)) is not None:
            if got.arbitration_id == SDO_TX:
                answers.append(bytes(got.data))
        assert len(answers) == 1
        assert struct.unpack_from("<I", answers[0], 4)[0] == emulator.units_per_rev
    finally:
        probe.shutdown()


@pytest.mark.parametrize(("command", "state"), [(0x02, "STOPPED"), (0x80, "PRE-OPERATIONAL")])
def test_a_heartbeat_saying_the_node_left_operational_restarts_it(command: int, state: str) -> None:
    """CiA 301 heartbeat (0x700 + node, one byte: 4 stopped, 5 operational, 127 pre-
    operational): a node another NMT master stopped sends no TPDO. The driver sees it in the
    heartbeat, configures and starts the node again and says so (recovered)."""
    from drivers.errors import EncoderRestarted

    channel = unique_channel("left-operational")
    clock = ManualClock()
    emulator = EncoderEmulator(channel, NODE, clock=clock)
    emulator._node.set_data(cia406.OD_PRODUCER_HEARTBEAT, 0, (50).to_bytes(2, "little"))
    encoder = CanEncoder(NODE, interface="virtual", channel=channel, clock=clock, threaded=False)
    other_master = can.Bus(interface="virtual", channel=channel)
    try:
        encoder.start(0.01)
        for _ in range(10):
            clock.advance(0.01)
            emulator.poll()
            encoder.poll()
        assert encoder.stats.left_operational == 0  # our own pre-operational did not count
        other_master.send(can.Message(arbitration_id=0, data=bytes((command, NODE)),
                                      is_extended_id=False))  # fmt: skip
        assert _until(lambda: emulator.state == state)
        with pytest.raises(EncoderRestarted, match=f"heartbeat: {state}") as caught:
            for _ in range(20):
                clock.advance(0.01)
                emulator.poll()
                encoder.poll()
        assert caught.value.recovered and emulator.state == "OPERATIONAL"
        assert encoder.stats.left_operational == 1
    finally:
        other_master.shutdown()
        encoder.close()
        emulator.close()


def test_an_error_of_a_stopped_node_is_found_in_its_error_register() -> None:
    """CiA 301: a STOPPED node sends its heartbeat and takes NMT, nothing else (no PDO, SDO
    answer or EMCY). An error it raises while stopped reaches no one by EMCY; the driver,
    which puts the node in PRE-OPERATIONAL before any SDO, reads it from 0x1001 when it starts
    the node again and reports it once (an EncoderEmergency without a code)."""
    from drivers.errors import EncoderEmergency, EncoderRestarted

    channel = unique_channel("stopped-emcy")
    clock = ManualClock()
    emulator = EncoderEmulator(channel, NODE, clock=clock)
    emulator._node.set_data(cia406.OD_PRODUCER_HEARTBEAT, 0, (50).to_bytes(2, "little"))
    faults: list[SensorFault] = []
    encoder = CanEncoder(
        NODE, interface="virtual", channel=channel, clock=clock, threaded=False,
        on_fault=faults.append,
    )  # fmt: skip
    other_master = can.Bus(interface="virtual", channel=channel)
    try:
        encoder.start(0.01)
        other_master.send(can.Message(arbitration_id=0, data=bytes((0x02, NODE)),
                                      is_extended_id=False))  # fmt: skip
        assert _until(lambda: emulator.state == "STOPPED")
        assert not emulator.emergency(0x4210, register=0x09)  # over-temperature, not sent
        for _ in range(20):
            clock.advance(0.01)
            emulator.poll()
            with contextlib.suppress(SensorFault):
                encoder.poll()
        assert emulator.state == "OPERATIONAL"
        assert [type(f) for f in faults] == [EncoderRestarted, EncoderEmergency]
        assert faults[0].recovered and encoder.stats.emergencies == 0
        assert (faults[1].code, faults[1].register) == (None, 0x09)
        assert "error register 0x09 after it left OPERATIONAL" in str(faults[1])
        encoder.check()  # both were raised in the loop above: nothing left
    finally:
        other_master.shutdown()
        encoder.close()
        emulator.close()


def test_an_error_already_sent_by_emcy_is_not_reported_again_on_restart() -> None:
    """The error register of an error the node did announce by EMCY (pre-operational or
    operational) says nothing new when the driver restarts the node: one fault, not two."""
    from drivers.errors import EncoderEmergency, EncoderRestarted

    channel = unique_channel("emcy-then-restart")
    clock = ManualClock()
    emulator = EncoderEmulator(channel, NODE, clock=clock)
    emulator._node.set_data(cia406.OD_PRODUCER_HEARTBEAT, 0, (50).to_bytes(2, "little"))
    faults: list[SensorFault] = []
    encoder = CanEncoder(
        NODE, interface="virtual", channel=channel, clock=clock, threaded=False,
        on_fault=faults.append,
    )  # fmt: skip
    other_master = can.Bus(interface="virtual", channel=channel)
    try:
        encoder.start(0.01)
        assert emulator.emergency(0x5000, register=0x81)  # operational: sent
        other_master.send(can.Message(arbitration_id=0, data=bytes((0x80, NODE)),
                                      is_extended_id=False))  # fmt: skip
        assert _until(lambda: emulator.state == "PRE-OPERATIONAL")
        for _ in range(20):
            clock.advance(0.01)
            emulator.poll()
            with contextlib.suppress(SensorFault):
                encoder.poll()
        assert [type(f) for f in faults] == [EncoderEmergency, EncoderRestarted]
        assert faults[0].code == 0x5000 and faults[1].recovered
    finally:
        other_master.shutdown()
        encoder.close()
        emulator.close()


def _until(condition: object, timeout: float = 2.0) -> bool:
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():  # type: ignore[operator]
            return True
        time.sleep(0.002)
    return False


def test_a_node_without_heartbeat_gets_one_so_a_stop_is_seen() -> None:
    """CiA 301: a STOPPED node answers no SDO and sends no PDO; its heartbeat (0x1017, off by
    default in the EDS) is the only thing it still says. The driver sets one on a node that
    has none, so another master's NMT stop is seen and the node started again."""
    from drivers.can_encoder.setup import HEARTBEAT_MS
    from drivers.errors import EncoderRestarted

    channel = unique_channel("no-heartbeat")
    clock = ManualClock()
    emulator = EncoderEmulator(channel, NODE, clock=clock)
    assert emulator._od_value(cia406.OD_PRODUCER_HEARTBEAT) == 0
    encoder = CanEncoder(NODE, interface="virtual", channel=channel, clock=clock, threaded=False)
    other_master = can.Bus(interface="virtual", channel=channel)
    try:
        encoder.start(0.01)
        assert emulator._od_value(cia406.OD_PRODUCER_HEARTBEAT) == HEARTBEAT_MS
        assert encoder.heartbeat_ms == HEARTBEAT_MS
        other_master.send(can.Message(arbitration_id=0, data=bytes((0x02, NODE)),
                                      is_extended_id=False))  # fmt: skip
        assert _until(lambda: emulator.state == "STOPPED")
        with pytest.raises(EncoderRestarted, match="heartbeat: STOPPED") as caught:
            for _ in range(round(2 * HEARTBEAT_MS / 10)):
                clock.advance(0.01)
                emulator.poll()
                encoder.poll()
        assert caught.value.recovered and emulator.state == "OPERATIONAL"
    finally:
        other_master.shutdown()
        encoder.close()
        emulator.close()


def test_a_heartbeat_already_set_is_left_alone() -> None:
    channel = unique_channel("own-heartbeat")
    clock = ManualClock()
    emulator = EncoderEmulator(channel, NODE, clock=clock)
    emulator._node.set_data(cia406.OD_PRODUCER_HEARTBEAT, 0, (750).to_bytes(2, "little"))
    encoder = CanEncoder(NODE, interface="virtual", channel=channel, clock=clock, threaded=False)
    try:
        encoder.start(0.01)
        assert emulator._od_value(cia406.OD_PRODUCER_HEARTBEAT) == 750
        assert encoder.heartbeat_ms == 750
    finally:
        encoder.close()
        emulator.close()
