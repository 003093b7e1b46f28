"""RehaStim2 driver against the ScienceMode2 emulator (manual clock unless said otherwise)."""

from __future__ import annotations

import itertools
import threading
import time

import pytest
import serial

import drivers.mock  # registers mock-rehastim2://
from drivers.base import ChannelStimulation, ManualClock
from drivers.errors import (
    StimulationErrorFault,
    StimulatorDisarmed,
    StimulatorFault,
    StimulatorLinkLost,
    StimulatorNack,
    StimulatorProtocolError,
    StimulatorReset,
    StimulatorTimeout,
    StimulatorUsageError,
)
from drivers.mock.rehastim2 import (
    RehaStim2Emulator,
    create_emulator,
    get_emulator,
    remove_emulator,
)
from drivers.rehastim2 import RehaStim2
from drivers.rehastim2.driver import INIT_CONFIRM_S, MAX_TRANSFER_RETRIES
from protocols import sciencemode2 as sm2
from tests.drivers.rehastim2_wire import run

_names = itertools.count()
C = sm2.Command


def stim(*entries: tuple[int, int, int]) -> list[ChannelStimulation]:
    return [ChannelStimulation(ch, pw, cur) for ch, pw, cur in entries]


# ---- URL handler and emulator ---------------------------------------------------------------


def test_url_opens_the_named_emulator(emulator: RehaStim2Emulator) -> None:
    url = f"mock-rehastim2://{emulator.name}"
    port = serial.serial_for_url(url, baudrate=460800, parity="E", timeout=0)
    assert type(port).__module__ == "drivers.mock.rehastim2_serial"
    assert port.emulator is emulator
    (frame,) = sm2.StreamDecoder().feed(port.read(100))
    assert sm2.decode_message(frame) == sm2.Init(1)
    assert get_emulator(emulator.name) is emulator
    with pytest.raises(LookupError, match="no emulator named"):
        get_emulator("nope-not-there")
    with pytest.raises(ValueError, match="exists already"):
        create_emulator(emulator.name)


def test_registration_is_idempotent() -> None:
    drivers.mock.register()
    drivers.mock.register()
    assert serial.protocol_handler_packages.count("drivers.mock") == 1


def test_emulator_sends_init_every_500_ms_until_acknowledged(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    run(clock, emulator, None, 2.0)
    inits = emulator.sent(C.INIT)
    assert [round(e.time - 100.0, 2) for e in inits] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert all(e.message == sm2.Init(1) for e in inits)
    # vendor 4.1: InitAck carries the *echo* packet number of the Init; any other is ignored
    wrong = (inits[-1].packet_number + 100) % 256
    emulator.host_write(sm2.encode_message(wrong, sm2.InitAck(0)))
    assert not emulator.acknowledged
    emulator.host_write(sm2.encode_message(inits[-1].packet_number, sm2.InitAck(0)))
    run(clock, emulator, None, 1.0)
    assert len(emulator.sent(C.INIT)) == 5 and emulator.acknowledged


def _ack_init(emulator: RehaStim2Emulator) -> None:
    """Answer the emulator's newest Init as the vendor requires (echo its packet number)."""
    emulator.host_write(sm2.encode_message(emulator.sent(C.INIT)[-1].packet_number, sm2.InitAck(0)))
    assert emulator.acknowledged


def _exchange(emulator: RehaStim2Emulator, raw: bytes) -> list[object]:
    emulator.host_reset_input()
    emulator.host_write(raw)
    frames = sm2.StreamDecoder().feed(emulator.host_read(1000))
    return [(f.packet_number, sm2.decode_message(f)) for f in frames]


def test_emulator_answers_with_results(emulator: RehaStim2Emulator) -> None:
    init = sm2.encode_message(9, sm2.InitChannelListMode((1, 2), 48))
    assert _exchange(emulator, init) == [(9, sm2.InitChannelListModeAck(-3))]  # no handshake yet
    _ack_init(emulator)
    assert _exchange(emulator, init) == [(9, sm2.InitChannelListModeAck(0))]
    one = sm2.encode(10, C.START_CHANNEL_LIST_MODE, bytes([0, 0, 100, 10]))  # 1 entry for 2 ch
    assert _exchange(emulator, one) == [(10, sm2.StartChannelListModeAck(-2))]
    bad_pw = sm2.encode(11, C.START_CHANNEL_LIST_MODE, bytes([0, 2, 0, 10, 0, 0, 100, 10]))
    assert _exchange(emulator, bad_pw) == [(11, sm2.StartChannelListModeAck(-2))]
    corrupt = bytearray(sm2.encode_message(12, sm2.GetStimulationMode()))
    corrupt[2] ^= 0x10
    # vendor 4.2: a refused GetStimulationModeAck ends after its result byte
    assert _exchange(emulator, bytes(corrupt)) == [(12, sm2.GetStimulationModeAck(-1, None))]
    assert _exchange(emulator, sm2.encode(13, 50)) == [(13, sm2.UnknownCommand(50))]
    assert _exchange(emulator, sm2.encode(14, C.INIT)) == [(14, sm2.UnknownCommand(C.INIT))]
    ok = sm2.encode(15, C.START_CHANNEL_LIST_MODE, bytes([0, 0, 200, 20, 1, 0, 100, 10]))
    assert _exchange(emulator, ok) == [(15, sm2.StartChannelListModeAck(0))]
    assert _exchange(emulator, init) == [(9, sm2.InitChannelListModeAck(-3))]  # stimulating
    assert emulator.output()[2].mode == 1 and emulator.output()[2].active
    stop = sm2.encode_message(16, sm2.StopChannelListMode())
    assert _exchange(emulator, stop) == [(16, sm2.StopChannelListModeAck(0))]
    assert not any(o.active for o in emulator.output().values())
    # vendor 3.6, Figure 4: StopChannelListMode leads back to *start mode*, not "initialised"
    assert emulator.mode == sm2.StimulationMode.START


def test_emulator_record_format(emulator: RehaStim2Emulator) -> None:
    _ack_init(emulator)
    first, received = emulator.record[0], emulator.received()[0]
    assert first.direction == "tx" and first.message == sm2.Init(1) and first.time == 100.0
    assert first.raw == sm2.encode_message(first.packet_number, sm2.Init(1))  # type: ignore[arg-type]
    assert (received.direction, received.command) == ("rx", 2)
    assert received.packet_number == first.packet_number  # the echo (4.1)
    assert received.message == sm2.InitAck(0)
    assert "handshake complete" in emulator.events()


def test_wrong_line_settings_garble_the_link(emulator: RehaStim2Emulator) -> None:
    port = serial.serial_for_url(f"mock-rehastim2://{emulator.name}", baudrate=115200, timeout=0)
    assert not emulator.line_ok
    port.write(sm2.encode_message(0, sm2.InitAck(0)))
    assert not emulator.acknowledged
    port.baudrate, port.parity = 460800, serial.PARITY_EVEN
    assert emulator.line_ok


# ---- driver: normal operation ---------------------------------------------------------------


def test_handshake(driver: RehaStim2, emulator: RehaStim2Emulator) -> None:
    assert emulator.acknowledged and emulator.line_ok
    assert driver.device_version == 1
    assert [e.message for e in emulator.received()] == [sm2.InitAck(0)]


def test_configure_update_stop(
    driver: RehaStim2,
    emulator: RehaStim2Emulator,
    faults: list[StimulatorFault],
    clock: ManualClock,
) -> None:
    driver.configure([2, 1], 40)
    assert driver.channels == (1, 2) and driver.frequency_hz == pytest.approx(40.0)
    init = emulator.received(C.INIT_CHANNEL_LIST_MODE)[-1].message
    assert init == sm2.InitChannelListMode((1, 2), 48)
    driver.update(stim((2, 100, 10), (1, 250, 30)))
    out = emulator.output()
    assert (out[1].active, out[1].pulse_width_us, out[1].current_mA) == (True, 250, 30)
    assert (out[2].active, out[2].pulse_width_us, out[2].current_mA) == (True, 100, 10)
    assert not out[3].active
    driver.update(stim((1, 0, 0), (2, 500, 130)))  # within t1 (25 ms): held, not sent yet
    assert emulator.output()[2].pulse_width_us == 100
    run(clock, emulator, driver, 0.05)  # sent once t1 passed, in force at the next tick
    assert emulator.output()[2].pulse_width_us == 500 and emulator.output()[1].current_mA == 0
    driver.stop()
    assert not emulator.stimulating and not any(o.active for o in emulator.output().values())
    assert emulator.mode == sm2.StimulationMode.START  # Figure 4
    driver.arm()  # the next trial: InitChannelListMode again, then the update
    driver.update(stim((1, 100, 5), (2, 100, 5)))
    assert emulator.stimulating
    assert [e.command for e in emulator.received()][-3:] == [C.STOP_CHANNEL_LIST_MODE,
        C.INIT_CHANNEL_LIST_MODE, C.START_CHANNEL_LIST_MODE]  # fmt: skip
    assert emulator.answers(sm2.Result.WRONG_MODE) == []
    assert faults == []


def test_answers_are_matched_by_packet_number(
    driver: RehaStim2, emulator: RehaStim2Emulator
) -> None:
    driver.configure([1], 20)
    ack = emulator.sent(C.INIT_CHANNEL_LIST_MODE_ACK)[-1]
    assert ack.packet_number == emulator.received(C.INIT_CHANNEL_LIST_MODE)[-1].packet_number
    # a stray ack with another packet number is ignored, not taken as the answer
    emulator.inject_bytes(sm2.encode_message(200, sm2.StartChannelListModeAck(0)))
    driver.update(stim((1, 100, 10)))
    assert driver.unexpected_answers == 1 and emulator.stimulating


def test_validation_happens_before_anything_is_sent(
    driver: RehaStim2, emulator: RehaStim2Emulator
) -> None:
    driver.configure([1, 2], 30)
    before = len(emulator.received())
    cases = [
        (stim((1, 10, 10), (2, 100, 10)), "pulse_width_us"),
        (stim((1, 100, 131), (2, 100, 10)), "current_mA"),
        (stim((1, 100, 10)), "stimulation channels"),
        (stim((1, 100, 10), (1, 100, 10)), "stimulation channels"),
        (stim((1, 100, 10), (3, 100, 10)), "stimulation channels"),
    ]
    for entries, parameter in cases:
        with pytest.raises(sm2.ParameterError) as info:
            driver.update(entries)
        assert info.value.parameter == parameter
    with pytest.raises(sm2.ParameterError, match="frequency_hz"):
        driver.configure([1], 60)
    with pytest.raises(sm2.ParameterError, match="channels"):
        driver.configure([9], 20)
    assert len(emulator.received()) == before


def test_keepalive_keeps_the_watchdog_quiet(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    driver.configure([1], 25)
    driver.update(stim((1, 200, 20)))
    run(clock, emulator, driver, 10.0)
    assert emulator.watchdog_expiries == 0 and emulator.stimulating
    times = [e.time for e in emulator.received()]
    # the InitAck, then 0.6 s without a repeated Init before the handshake stands (5.3)
    assert emulator.received()[0].command == C.INIT_ACK
    assert times[1] - times[0] == pytest.approx(INIT_CONFIRM_S, abs=0.002)  # < 1.2 s watchdog
    gaps = [b - a for a, b in itertools.pairwise(times[1:])]
    assert max(gaps) <= 0.26  # 250 ms keep-alive: far inside the 500 ms requirement
    assert times[-1] >= clock.now() - 0.26
    assert emulator.received(C.GET_STIMULATION_MODE)
    assert driver.faults == []


def test_frozen_driver_lets_the_watchdog_expire(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock, faults: list
) -> None:
    driver.configure([1], 25)
    driver.update(stim((1, 200, 20)))
    last_rx = emulator.received()[-1].time
    run(clock, emulator, None, 1.19)
    assert emulator.stimulating
    run(clock, emulator, None, 0.05)
    assert not emulator.stimulating and emulator.watchdog_expiries == 1
    assert not any(o.active for o in emulator.output().values())
    assert 1.2 < emulator.sent(C.INIT)[-1].time - last_rx < 1.2 + 0.0101  # first poll after 1.2 s
    with pytest.raises(StimulatorReset):
        driver.service()
    assert isinstance(faults[-1], StimulatorReset)
    assert emulator.acknowledged  # the driver answered the new Init
    sent = len(emulator.received())
    with pytest.raises(StimulatorDisarmed):  # the device is in start mode: refused, not sent
        driver.update(stim((1, 200, 20)))
    assert len(emulator.received()) == sent
    driver.configure([1], 25)
    driver.update(stim((1, 200, 20)))
    assert emulator.stimulating


def test_line_garbage_from_the_device_is_skipped(
    driver: RehaStim2, emulator: RehaStim2Emulator
) -> None:
    driver.configure([1], 25)
    good = sm2.encode_message(250, sm2.StartChannelListModeAck(0))
    emulator.inject_bytes(b"\x00\xf0\x81\x13" + good[:7] + b"\xf0\x0f\x81\xff")
    driver.update(stim((1, 100, 10)))
    driver.service()
    assert emulator.stimulating and driver.faults == []
    assert sum(driver.dropped_frames.values()) >= 2


# ---- driver: faults -------------------------------------------------------------------------


def test_unsolicited_negative_ack_and_malformed_answer_are_faults(
    driver: RehaStim2, emulator: RehaStim2Emulator, faults: list
) -> None:
    emulator.inject_bytes(sm2.encode_message(77, sm2.StopChannelListModeAck(-8)))
    with pytest.raises(StimulatorNack) as info:
        driver.service()
    assert info.value.result == sm2.Result.BUSY and info.value.command == C.STOP_CHANNEL_LIST_MODE
    emulator.inject_bytes(sm2.encode(78, C.INIT_CHANNEL_LIST_MODE_ACK, b""))
    with pytest.raises(StimulatorProtocolError, match="malformed"):
        driver.service()
    assert len(faults) == 2


def test_update_before_configure_is_refused_without_sending(
    driver: RehaStim2, emulator: RehaStim2Emulator
) -> None:
    """Start in start mode would be answered -3 (Figure 4): the driver does not send it."""
    sent = len(emulator.received())
    with pytest.raises(StimulatorDisarmed):
        driver.update(stim((1, 100, 10)))
    assert len(emulator.received()) == sent


def test_wrong_mode_answer_is_a_nack(
    driver: RehaStim2, emulator: RehaStim2Emulator, faults: list
) -> None:
    """Vendor 5.1 -3: a command the device refuses in its mode is a typed NACK fault."""
    with pytest.raises(StimulatorNack) as info:
        driver._command(sm2.StartChannelListMode((sm2.ChannelPulse(100, 10),)))
    assert info.value.result == -3 and info.value.command == C.START_CHANNEL_LIST_MODE
    assert faults == [info.value]


def test_busy_answer_to_an_update_resends_it(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock, faults: list
) -> None:
    """Vendor 5.1 -8 "wait for the response packet": a busy update was not executed; the
    driver sends the newest value again at the next t1 instead of failing the trial."""
    driver.configure([1], 25)
    emulator.inject_busy(1)
    driver.update(stim((1, 100, 10)))
    assert driver.busy_answers == 1 and not emulator.stimulating
    run(clock, emulator, driver, 0.05)
    assert emulator.stimulating and faults == []
    assert len(emulator.received(C.START_CHANNEL_LIST_MODE)) == 2


def test_busy_answer_to_configure_is_a_nack(driver: RehaStim2, emulator: RehaStim2Emulator) -> None:
    emulator.inject_busy(1)
    with pytest.raises(StimulatorNack, match="busy") as info:
        driver.configure([1], 25)
    assert info.value.result == sm2.Result.BUSY


def _forged_pulse(pulse_width_us: int, current_mA: int) -> sm2.ChannelPulse:
    pulse = object.__new__(sm2.ChannelPulse)  # bypasses validation on purpose
    object.__setattr__(pulse, "pulse_width_us", pulse_width_us)
    object.__setattr__(pulse, "current_mA", current_mA)
    object.__setattr__(pulse, "mode", 0)
    return pulse


@pytest.mark.parametrize(("pw", "cur"), [(501, 10), (100, 131)])  # 1-19 us: raised (4.3)
def test_parameter_nack_for_values_forced_past_validation(
    driver: RehaStim2, emulator: RehaStim2Emulator, faults: list, pw: int, cur: int
) -> None:
    driver.configure([1], 25)
    with pytest.raises(StimulatorNack) as info:
        driver._command(sm2.StartChannelListMode((_forged_pulse(pw, cur),)))
    assert info.value.result == sm2.Result.PARAMETER_ERROR
    assert not emulator.stimulating and faults == [info.value]


def test_transfer_error_nack(
    driver: RehaStim2,
    emulator: RehaStim2Emulator,
    clock: ManualClock,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    driver.configure([1], 25)
    real = sm2.encode_message

    def corrupting(pkt: int, message: object) -> bytes:
        raw = bytearray(real(pkt, message))  # type: ignore[arg-type]
        if message.COMMAND == C.START_CHANNEL_LIST_MODE:  # type: ignore[attr-defined]
            raw[2] ^= 0x01  # checksum
        return bytes(raw)

    monkeypatch.setattr(sm2, "encode_message", corrupting)
    # vendor 5.2/5.3: each -1 answer means "not executed", the update goes again; only
    # MAX_TRANSFER_RETRIES in a row are retried, the next one is a fault
    with pytest.raises(StimulatorNack) as info:
        driver.update(stim((1, 100, 10)))
        run(clock, emulator, driver, 1.0)
    assert info.value.result == sm2.Result.TRANSFER_ERROR
    damaged = [e for e in emulator.record if e.note == "bad_crc"]
    assert len(damaged) == MAX_TRANSFER_RETRIES + 1 and driver.transfer_errors == 3


def test_stimulation_error_reaches_the_caller(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock, faults: list
) -> None:
    driver.configure([1, 2], 25)
    driver.update(stim((1, 100, 10), (2, 100, 10)))
    emulator.inject_stimulation_error(sm2.ErrorCode.EMERGENCY_SWITCH)
    assert not emulator.stimulating
    clock.advance(0.01)
    with pytest.raises(StimulationErrorFault) as info:
        driver.service()
    assert info.value.code == -1 and "emergency switch" in str(info.value)
    assert faults == [info.value] and info.value.time == clock.now()
    assert driver.expected_mode == sm2.StimulationMode.START
    driver.service()  # raised once; the fault history keeps it
    assert driver.faults == [info.value]


def test_stimulation_error_during_an_update_is_raised_by_that_update(
    driver: RehaStim2, emulator: RehaStim2Emulator, faults: list
) -> None:
    driver.configure([1], 25)
    driver.update(stim((1, 100, 10)))
    emulator.inject_stimulation_error(sm2.ErrorCode.ELECTRODE)
    sent = len(emulator.received())
    with pytest.raises(StimulationErrorFault):  # read before anything is sent: no -3 answer
        driver.update(stim((1, 120, 10)))
    with pytest.raises(StimulatorDisarmed):  # back in start mode: refused until re-armed
        driver.update(stim((1, 120, 10)))
    assert len(emulator.received()) == sent
    assert [type(f) for f in faults] == [StimulationErrorFault]


def test_fault_callback_may_stop_the_device(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    # The session's fault handler calls stop() from inside on_fault: no deadlock, stop on wire.
    stops: list[float] = []
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock)

    def on_fault(fault: StimulatorFault) -> None:
        drv.stop()
        stops.append(emulator.received()[-1].time)

    drv.on_fault = on_fault
    drv.connect()
    drv.configure([1], 25)
    drv.update(stim((1, 100, 10)))
    emulator.inject_stimulation_error(sm2.ErrorCode.ELECTRODE)
    clock.advance(0.01)
    with pytest.raises(StimulationErrorFault):
        drv.service()
    assert stops == [clock.now()]
    assert emulator.received()[-1].command == C.STOP_CHANNEL_LIST_MODE
    drv.close()


def test_port_vanishing_mid_stream(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock, faults: list
) -> None:
    driver.configure([1], 25)
    driver.update(stim((1, 100, 10)))
    run(clock, emulator, driver, 0.5)
    emulator.disconnect()
    clock.advance(0.3)
    with pytest.raises(StimulatorLinkLost) as info:
        driver.service()
    assert faults == [info.value] and isinstance(info.value.__cause__, serial.SerialException)
    for call in (lambda: driver.update(stim((1, 100, 10))), driver.stop, driver.service):
        with pytest.raises(StimulatorLinkLost):
            call()
    assert len(faults) == 1  # reported once, raised on every call
    driver.close()  # does not raise
    run(clock, emulator, None, 1.0)  # the device's watchdog stops it: the link is known dead
    assert not emulator.stimulating and emulator.watchdog_expiries == 1


def test_port_vanishing_during_a_command(driver: RehaStim2, emulator: RehaStim2Emulator) -> None:
    driver.configure([1], 25)
    emulator.disconnect()
    with pytest.raises(StimulatorLinkLost):
        driver.update(stim((1, 100, 10)))


def test_answer_timeout(
    emulator: RehaStim2Emulator, clock: ManualClock, faults: list[StimulatorFault]
) -> None:
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append,
                    answer_timeout=0.02)  # fmt: skip
    drv.connect()
    emulator.drop_answers()
    with pytest.raises(StimulatorTimeout) as info:
        drv.configure([1], 25)
    assert info.value.command == C.INIT_CHANNEL_LIST_MODE and faults == [info.value]
    assert emulator.mode == sm2.StimulationMode.INITIALISED  # executed, answer lost
    drv.close()


def test_keepalive_answer_timeout(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock, faults: list
) -> None:
    emulator.drop_answers()
    with pytest.raises(StimulatorTimeout) as info:
        run(clock, emulator, driver, 1.0)
    assert info.value.command == C.GET_STIMULATION_MODE and faults == [info.value]


def test_keepalive_detects_an_unexpected_mode(
    driver: RehaStim2, emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    driver.configure([1], 25)
    driver.update(stim((1, 100, 10)))
    emulator.mode = sm2.StimulationMode.START  # the device silently left stimulation
    with pytest.raises(StimulatorProtocolError, match="mode 0, expected 2"):
        run(clock, emulator, driver, 0.5)


def test_incompatible_protocol_version(clock: ManualClock) -> None:
    emulator = create_emulator(f"test-{next(_names)}", clock=clock, protocol_version=7)
    try:
        drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock)
        with pytest.raises(StimulatorProtocolError, match="version 7"):
            drv.connect()
        assert emulator.received(C.INIT_ACK)[-1].message == sm2.InitAck(-5)
        assert not emulator.acknowledged
    finally:
        remove_emulator(emulator.name)


def test_handshake_timeout_and_usage_errors(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    emulator.drop_answers()
    emulator.host_reset_input()  # the power-on Init is gone: the device says nothing
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock)
    drv.stop()  # a no-op before connect
    with pytest.raises(StimulatorUsageError):
        drv.configure([1], 20)
    with pytest.raises(StimulatorTimeout):
        drv.connect(timeout=0.02)
    emulator.drop_answers(False)
    emulator.poll(clock.advance(0.5))
    drv.connect()
    drv.close()
    drv.close()
    with pytest.raises(StimulatorUsageError):
        drv.update(stim((1, 100, 10)))
    with pytest.raises(StimulatorLinkLost):
        RehaStim2("/dev/definitely-not-a-port", clock).connect()


def test_close_stops_stimulation(driver: RehaStim2, emulator: RehaStim2Emulator) -> None:
    driver.configure([1], 25)
    driver.update(stim((1, 100, 10)))
    driver.close()
    assert not emulator.stimulating
    assert emulator.received()[-1].command == C.STOP_CHANNEL_LIST_MODE


def test_emergency_stop_from_another_thread_while_a_command_waits() -> None:
    name = f"test-rt-{next(_names)}"
    emulator = create_emulator(name)  # real clock: the worker really waits
    drv = RehaStim2(f"mock-rehastim2://{name}", answer_timeout=0.5, background=False)
    try:
        drv.connect()
        drv.configure([1], 25)
        drv.update(stim((1, 100, 10)))
        emulator.drop_answers()
        done = threading.Event()

        def blocked_command() -> None:
            with pytest.raises(StimulatorTimeout):
                drv._command(sm2.GetStimulationMode())
            done.set()

        worker = threading.Thread(target=blocked_command)
        worker.start()
        while not emulator.received(C.GET_STIMULATION_MODE):
            time.sleep(0.001)
        drv.emergency_stop()  # does not wait for the waiting command
        assert not done.is_set()
        assert emulator.received()[-1].command == C.STOP_CHANNEL_LIST_MODE
        assert not emulator.stimulating
        with pytest.raises(StimulatorDisarmed):
            drv.update(stim((1, 100, 10)))
        worker.join(2.0)
        assert done.is_set()  # the command timed out as it should (its answer was dropped)
        emulator.drop_answers(False)
    finally:
        drv.close()
        remove_emulator(name)


@pytest.mark.rt  # real clock: the driver's keep-alive thread against the watchdog
def test_real_time_background_keepalive() -> None:
    name = f"test-rt-{next(_names)}"
    emulator = create_emulator(name)  # real clock, its own poll thread
    faults: list[StimulatorFault] = []
    try:
        drv = RehaStim2(f"mock-rehastim2://{name}", on_fault=faults.append)
        drv.connect()
        drv.configure([1, 2], 40)
        drv.update(stim((1, 100, 10), (2, 100, 10)))
        time.sleep(1.6)  # longer than the device's 1.2 s watchdog
        assert emulator.stimulating and emulator.watchdog_expiries == 0
        # the emulator's default latency on the real clock: 10-24 ms typical, 100 ms at most
        assert emulator.delivered_pulses and min(drv.answer_latencies) >= 0.009
        assert max(drv.answer_latencies) <= drv.answer_timeout
        emulator.inject_stimulation_error(-2)
        deadline = time.monotonic() + 1.0
        while not faults and time.monotonic() < deadline:
            time.sleep(0.005)
        assert isinstance(faults[0], StimulationErrorFault)  # found by the background thread
        with pytest.raises(StimulationErrorFault):
            drv.update(stim((1, 100, 10), (2, 100, 10)))
        drv.close()
    finally:
        remove_emulator(name)
