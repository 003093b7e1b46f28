"""RehaStim2 emulator and driver on points where an audit against HASOMED's ScienceMode2 v1.24
(docs/spec/vendor/) found them differing from the text; each test names its section."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import ChannelStimulation, ManualClock
from drivers.errors import StimulatorNack
from drivers.mock.emulator_base import Latency
from drivers.mock.rehastim2 import RehaStim2Emulator
from drivers.rehastim2 import RehaStim2
from protocols import sciencemode2 as sm2
from tests.drivers.rehastim2_wire import connected_driver, handshake, new_emulator, send

C, M, R = sm2.Command, sm2.StimulationMode, sm2.Result


def _raw_start(pulse_width_us: int, current_mA: int) -> bytes:
    return bytes((0, pulse_width_us >> 8, pulse_width_us & 0xFF, current_mA))


def test_pulse_widths_below_20_us_are_raised_to_20_by_the_device(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """4.3 StartChannelListMode / SinglePulse: "in current version [20, 500] us, if (pw < 20)
    then pw = 20": accepted, delivered as 20 us (the driver itself never sends 1-19)."""
    handshake(emulator)
    assert send(emulator, 1, sm2.InitChannelListMode((1,), 78))[0][1].ok  # type: ignore[union-attr]
    emulator.host_reset_input()
    emulator.host_write(sm2.encode(2, C.START_CHANNEL_LIST_MODE, _raw_start(5, 12)))
    (frame,) = sm2.StreamDecoder().feed(emulator.host_read(100))
    assert sm2.decode_message(frame) == sm2.StartChannelListModeAck(R.OK)
    pulse = emulator.delivered_pulses[-1]
    assert (pulse.pulse_width_us, pulse.current_mA) == (20, 12)
    assert send(emulator, 3, sm2.StopChannelListMode())[0][1].ok  # type: ignore[union-attr]
    emulator.host_reset_input()
    emulator.host_write(sm2.encode(4, C.SINGLE_PULSE, bytes((0, 0, 19, 10))))
    (frame,) = sm2.StreamDecoder().feed(emulator.host_read(100))
    assert sm2.decode_message(frame) == sm2.SinglePulseAck(R.OK)
    assert sm2.as_device_reads(C.SINGLE_PULSE, bytes((0, 0, 0, 10))) == bytes((0, 0, 0, 10))


def test_one_shot_channel_list_is_processed_once_per_start_or_update(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """1.3 OSCLM: main time code 0; "processing of the channel list is not automatically
    repeated ... processed once ... only if the start/update command is issued"."""
    handshake(emulator)
    assert send(emulator, 1, sm2.InitChannelListMode((1,), 0))[0][1].ok  # type: ignore[union-attr]
    start = sm2.StartChannelListMode((sm2.ChannelPulse(200, 20),))
    assert send(emulator, 2, start)[0][1].ok  # type: ignore[union-attr]
    clock.advance(0.5)
    emulator.poll()
    assert len(emulator.delivered_pulses) == 1
    update = sm2.StartChannelListMode((sm2.ChannelPulse(300, 30),))
    assert send(emulator, 3, update)[0][1].ok  # type: ignore[union-attr]
    clock.advance(0.5)
    emulator.poll()
    assert [(p.pulse_width_us, p.current_mA) for p in emulator.delivered_pulses] == [
        (200, 20),
        (300, 30),
    ]
    assert emulator.mode == M.STARTED and not emulator.pulsing


def _stimulating(emu: RehaStim2Emulator, clock: ManualClock) -> RehaStim2:
    """A connected driver, configured for channel 1 at 25 Hz, its first update sent."""
    drv = connected_driver(emu, clock)
    drv.configure([1], 25)
    drv.update([ChannelStimulation(1, 200, 20)])
    return drv


def _corrupt_first(monkeypatch: pytest.MonkeyPatch, command: int, times: int) -> None:
    real = sm2.encode_message
    left = [times]

    def corrupting(pkt: int, message: object) -> bytes:
        raw = bytearray(real(pkt, message))  # type: ignore[arg-type]
        if command == message.COMMAND and left[0] > 0:  # type: ignore[attr-defined]
            left[0] -= 1
            raw[2] ^= 0x01  # checksum: the device answers -1 (5.2)
        return bytes(raw)

    monkeypatch.setattr(sm2, "encode_message", corrupting)


def test_an_update_damaged_on_the_line_is_sent_again(
    emulator: RehaStim2Emulator, clock: ManualClock, monkeypatch: pytest.MonkeyPatch
) -> None:
    """5.2: a checksum error is answered with the transfer error code and not executed; 5.3:
    the PC sends the command again. The trial goes on, nothing is raised."""
    drv = connected_driver(emulator, clock)
    drv.configure([1], 25)
    _corrupt_first(monkeypatch, C.START_CHANNEL_LIST_MODE, 1)
    drv.update([ChannelStimulation(1, 200, 20)])
    for _ in range(10):
        clock.advance(0.01)
        drv.service()
        emulator.poll()
    assert emulator.stimulating and emulator.output()[1].current_mA == 20
    assert drv.transfer_errors == 1 and drv.faults == []
    drv.close()


def test_a_stop_damaged_on_the_line_is_sent_again(
    emulator: RehaStim2Emulator, clock: ManualClock, monkeypatch: pytest.MonkeyPatch
) -> None:
    """StopChannelListModeAck lists only 0 and -1: a -1 stop did not stop (5.2), so stop()
    sends it again (5.3) and returns once the device has stopped."""
    drv = _stimulating(emulator, clock)
    _corrupt_first(monkeypatch, C.STOP_CHANNEL_LIST_MODE, 2)
    drv.stop()
    assert not emulator.stimulating and drv.faults == []
    assert [e.note for e in emulator.record if e.direction == "rx"][-3:] == [
        "bad_crc",
        "bad_crc",
        "",
    ]
    drv.close()


def test_an_emergency_stop_damaged_on_the_line_goes_again_with_the_keepalive(
    emulator: RehaStim2Emulator, clock: ManualClock, monkeypatch: pytest.MonkeyPatch
) -> None:
    drv = _stimulating(emulator, clock)
    _corrupt_first(monkeypatch, C.STOP_CHANNEL_LIST_MODE, 1)
    drv.emergency_stop()
    assert emulator.stimulating  # the damaged stop was not executed
    clock.advance(0.02)
    drv.service()
    assert not emulator.stimulating and drv.faults == []
    drv.close()


def _damage_answers(
    emu: RehaStim2Emulator, monkeypatch: pytest.MonkeyPatch, ack: int, times: int
) -> None:
    """The device's answers `ack` reach the PC with a bad checksum `times` times."""
    real = emu._emit
    left = [times]

    def emit(pkt: int, message: object) -> None:
        if ack != message.COMMAND or left[0] == 0:  # type: ignore[attr-defined]
            real(pkt, message)
            return
        left[0] -= 1
        raw = bytearray(sm2.encode_message(pkt, message))  # type: ignore[arg-type]
        raw[2] ^= 0x01
        emu._tx += raw
        emu._log("tx", pkt, ack, message, bytes(raw), "damaged on the line")

    monkeypatch.setattr(emu, "_emit", emit)


@pytest.mark.parametrize("times", [1, 3])
def test_a_damaged_answer_to_an_update_sends_it_again(
    emulator: RehaStim2Emulator,
    clock: ManualClock,
    monkeypatch: pytest.MonkeyPatch,
    times: int,
) -> None:
    """5.3 "Response is not received by PC or has transfer error": the PC checks and, if
    necessary, sends the command again. A StartChannelListMode is valid in both modes it can
    have left the device in (Figure 4), so the driver sends the newest value again."""
    drv = connected_driver(emulator, clock)
    drv.configure([1], 25)
    _damage_answers(emulator, monkeypatch, C.START_CHANNEL_LIST_MODE_ACK, times)
    drv.update([ChannelStimulation(1, 200, 20)])
    for _ in range(30):
        clock.advance(0.01)
        drv.service()
        emulator.poll()
    assert len(emulator.received(C.START_CHANNEL_LIST_MODE)) == times + 1
    assert (
        drv.faults == [] and drv.transfer_errors == times and drv.dropped_frames["bad_crc"] == times
    )
    assert drv.delivered() == [ChannelStimulation(1, 200, 20)]
    drv.close()


def test_a_damaged_answer_to_a_stop_and_to_the_keepalive_are_not_faults(
    emulator: RehaStim2Emulator, clock: ManualClock, monkeypatch: pytest.MonkeyPatch
) -> None:
    drv = _stimulating(emulator, clock)
    _damage_answers(emulator, monkeypatch, C.GET_STIMULATION_MODE_ACK, 1)
    for _ in range(60):  # 0.6 s: keep-alives go out every 0.25 s
        clock.advance(0.01)
        drv.service()
        emulator.poll()
    monkeypatch.undo()
    _damage_answers(emulator, monkeypatch, C.STOP_CHANNEL_LIST_MODE_ACK, 1)
    drv.stop()
    assert len(emulator.received(C.STOP_CHANNEL_LIST_MODE)) == 2
    assert drv.faults == [] and drv.transfer_errors == 2 and not emulator.stimulating
    drv.close()


@pytest.mark.parametrize("direction", ["to the device", "to the PC"])
def test_stops_damaged_beyond_the_budget_are_a_fault(
    emulator: RehaStim2Emulator,
    clock: ManualClock,
    monkeypatch: pytest.MonkeyPatch,
    direction: str,
) -> None:
    """After MAX_TRANSFER_RETRIES in a row the line is not trusted: a -1 answer is a
    StimulatorNack, a damaged answer ends in a StimulatorTimeout (both reach the caller)."""
    from drivers.errors import StimulatorTimeout

    drv = connected_driver(emulator, clock)
    drv.configure([1], 25)
    if direction == "to the device":
        _corrupt_first(monkeypatch, C.STOP_CHANNEL_LIST_MODE, 100)
    else:
        _damage_answers(emulator, monkeypatch, C.STOP_CHANNEL_LIST_MODE_ACK, 100)
    with pytest.raises((StimulatorNack, StimulatorTimeout)) as info:
        drv.stop()
    expected = StimulatorNack if direction == "to the device" else StimulatorTimeout
    assert type(info.value) is expected
    assert getattr(info.value, "result", R.TRANSFER_ERROR) == R.TRANSFER_ERROR
    monkeypatch.undo()
    drv.close()


_garbage = st.lists(
    st.sampled_from([0xF0, 0x81, 0x55, 0xA5, 0x5A, 0xD4, 0x00, 0x20, 0x21]) | st.integers(0, 255),
    max_size=80,
).map(lambda b: bytes(x for x in b if x != 0x0F))  # no stop byte: no frame of its own


@settings(max_examples=40, deadline=None)
@given(st.lists(_garbage, min_size=1, max_size=12))
def test_line_garbage_between_answers_never_reaches_the_caller(chunks: list[bytes]) -> None:
    """5.2 "Packet frame error ... the received bytes are rejected up to the second start
    byte": noise on the device -> PC line, between and inside the gaps of real answers, is
    dropped by the driver's reader; every answer after it is still found, no fault."""
    from drivers.mock.rehastim2 import remove_emulator

    clock = ManualClock(5.0)
    emu = new_emulator(clock, Latency.none())
    try:
        drv = connected_driver(emu, clock)
        drv.configure([1, 2], 25)
        for i, chunk in enumerate(chunks):
            emu.inject_bytes(chunk)
            drv.update([ChannelStimulation(1, 100 + i, 10), ChannelStimulation(2, 200, 20)])
            for _ in range(5):
                clock.advance(0.01)
                drv.service()
                emu.poll()
        assert drv.faults == []
        assert emu.output()[1].pulse_width_us == 100 + len(chunks) - 1
        drv.close()
        assert not emu.stimulating
    finally:
        remove_emulator(emu.name)
