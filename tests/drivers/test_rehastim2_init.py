"""The ScienceMode2 connection handshake when an InitAck is lost on the line (vendor v1.24,
docs/spec/vendor/): 2.3 InitRepetitionTime 500 ms; 4.1 Init / InitAck (echo packet number);
5.2 "Init connection error: there is no response to the Init command -> the Init command is
sent again after InitRepetitionTime"; 5.3 "InitAck is not received by RehaStim2 or has a
transfer error -> RehaStim2 repeats Init after InitRepetitionTime". A repeated Init is the same
handshake, not a reset of the device (that one follows the 1.2 s watchdog, 5.2).

Manual clock, no emulator latency unless stated."""

from __future__ import annotations

import contextlib
import itertools

import pytest

import drivers.mock  # noqa: F401  (registers mock-rehastim2://)
from drivers.base import ChannelStimulation, ManualClock
from drivers.errors import StimulatorFault, StimulatorProtocolError, StimulatorReset
from drivers.mock.rehastim2 import (
    INIT_PERIOD_S,
    RehaStim2Emulator,
)
from drivers.rehastim2 import RehaStim2
from drivers.rehastim2.driver import INIT_CONFIRM_S
from protocols import sciencemode2 as sm2
from tests.drivers.rehastim2_wire import run

C = sm2.Command
_names = itertools.count()


def _pulse() -> list[ChannelStimulation]:
    return [ChannelStimulation(1, 200, 20)]


def test_emulator_repeats_init_when_the_init_ack_is_lost(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """5.3: an InitAck the device does not receive leaves it unconnected; it repeats Init after
    InitRepetitionTime (2.3, 500 ms) with its own packet counter, and an InitAck echoing the
    repeat's packet number completes the handshake (4.1)."""
    first = emulator.sent(C.INIT)[-1]
    emulator.lose_received(C.INIT_ACK)
    emulator.host_write(sm2.encode_message(first.packet_number, sm2.InitAck(0)))
    assert not emulator.acknowledged and emulator.received(C.INIT_ACK) == []
    emulator.poll(clock.advance(INIT_PERIOD_S - 0.01))
    assert len(emulator.sent(C.INIT)) == 1
    emulator.poll(clock.advance(0.01))
    repeat = emulator.sent(C.INIT)[-1]
    assert repeat.time - first.time == pytest.approx(0.5)
    emulator.host_write(sm2.encode_message(repeat.packet_number, sm2.InitAck(0)))
    assert emulator.acknowledged
    assert [e.packet_number for e in emulator.received(C.INIT_ACK)] == [repeat.packet_number]


def test_a_lost_init_ack_at_connect_is_answered_again_and_is_no_reset(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """5.3: the driver cannot see an InitAck arrive; only a repeated Init tells it was lost.
    connect() answers every Init and returns once InitRepetitionTime (plus MaxResponseTime,
    2.3) has passed without a repeat, so the first command finds the device connected."""
    faults: list[StimulatorFault] = []
    emulator.lose_received(C.INIT_ACK)
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append)
    try:
        drv.connect()
        assert emulator.acknowledged and len(emulator.sent(C.INIT)) == 2
        assert drv.init_repeats == 1
        assert clock.now() - emulator.sent(C.INIT)[-1].time >= INIT_CONFIRM_S
        drv.configure([1], 25)  # not refused (-3) by a device still waiting for its InitAck
        drv.update(_pulse())
        run(clock, emulator, drv, 2.0)
        assert emulator.stimulating and emulator.watchdog_expiries == 0
        assert faults == []
    finally:
        drv.close()


def test_a_repeated_init_after_a_reset_is_one_reset(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """The watchdog expires (5.2: stimulation stopped, modes reset, Init sent): one
    StimulatorReset. The driver's InitAck to that Init is lost, so the device repeats Init
    0.5 s later (5.3): the same reset, answered again, not a second one. configure() waits
    until the handshake stands and then brings the device back."""
    faults: list[StimulatorFault] = []
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append)
    try:
        drv.connect()
        drv.configure([1], 25)
        drv.update(_pulse())
        run(clock, emulator, None, 1.25)  # the driver is frozen: the watchdog expires
        assert emulator.watchdog_expiries == 1 and not emulator.stimulating
        emulator.lose_received(C.INIT_ACK)
        with pytest.raises(StimulatorReset):
            drv.service()
        assert not emulator.acknowledged  # the InitAck was lost
        run(clock, emulator, drv, 0.55)  # the repeat comes and is answered
        assert emulator.acknowledged and drv.init_repeats == 1
        drv.configure([1], 25)
        drv.update(_pulse())
        run(clock, emulator, drv, 1.0)
        assert emulator.stimulating
        assert [type(f) for f in faults] == [StimulatorReset]
    finally:
        drv.close()


def test_configure_right_after_a_reset_waits_for_the_repeated_init(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """A session re-configures as soon as it hears of the reset; with the InitAck lost the
    device would refuse (or, undocumented, ignore) the command until it has its InitAck. So
    configure() first lets InitRepetitionTime pass: the repeat is answered, then it sends."""
    faults: list[StimulatorFault] = []
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append)
    try:
        drv.connect()
        drv.configure([1], 25)
        run(clock, emulator, None, 1.25)
        emulator.lose_received(C.INIT_ACK)
        with pytest.raises(StimulatorReset):
            drv.service()
        drv.configure([1], 25)
        assert emulator.acknowledged and emulator.mode == sm2.StimulationMode.INITIALISED
        assert emulator.answers(sm2.Result.WRONG_MODE) == []
        assert [type(f) for f in faults] == [StimulatorReset]
    finally:
        drv.close()


def test_a_second_reset_after_the_handshake_stood_is_a_reset(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """Once the device has executed a command after the Init (or InitRepetitionTime passed
    without a repeat) an Init means a new reset (5.2), whatever its timing."""
    faults: list[StimulatorFault] = []
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append)
    try:
        drv.connect()
        for _ in range(2):
            drv.configure([1], 25)
            drv.update(_pulse())
            run(clock, emulator, None, 1.25)
            with pytest.raises(StimulatorReset):
                drv.service()
        assert [type(f) for f in faults] == [StimulatorReset, StimulatorReset]
    finally:
        drv.close()


def test_init_repeated_without_end_is_a_clear_fault(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """Every InitAck lost (a line that garbles host-to-device only): connect() gives up after
    a few repeats with a fault that says so, instead of answering Init for ever."""
    emulator.lose_received(C.INIT_ACK, 100)
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock)
    with pytest.raises(StimulatorProtocolError, match="repeated Init"):
        drv.connect(timeout=5.0)
    drv.close()


def test_init_repeated_without_end_mid_session_is_said_once(
    emulator: RehaStim2Emulator, clock: ManualClock
) -> None:
    """After a reset, every InitAck lost: one StimulatorReset, then one fault saying the device
    does not hear the PC (not one per repeat); each repeat is still answered."""
    faults: list[StimulatorFault] = []
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append)
    try:
        drv.connect()
        drv.configure([1], 25)
        run(clock, emulator, None, 1.25)
        emulator.lose_received(C.INIT_ACK, 100)
        for _ in range(400):  # 4 s: eight Inits
            clock.advance(0.01)
            emulator.poll()
            with contextlib.suppress(StimulatorFault):
                drv.service()
        assert [type(f) for f in faults] == [StimulatorReset, StimulatorProtocolError]
        assert "repeated Init 4 times" in str(faults[1])
        inits = len(emulator.sent(C.INIT))
        assert len(emulator.received(C.INIT_ACK)) == 1  # the one before the losses
        assert drv.init_repeats == inits - 2 and not emulator.acknowledged  # connect, reset
    finally:
        drv.close()
