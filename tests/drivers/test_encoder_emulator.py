"""The encoder emulator at wire level: raw CAN frames as in hardware.md, no canopen client."""

from __future__ import annotations

import time
from collections.abc import Iterator

import can
import pytest

from drivers.base import ManualClock
from drivers.mock.encoder import MAX_TPDO_BURST, EncoderEmulator, unique_channel

NODE = 4


class Wire:
    def __init__(self, variant: str = "cyclic_timer") -> None:
        self.channel = unique_channel("test-emu")
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.clock = ManualClock()
        self.emu = EncoderEmulator(self.channel, NODE, clock=self.clock, variant=variant)  # type: ignore[arg-type]

    def send(self, can_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def recv(self, can_id: int | None = None, timeout: float = 1.0) -> can.Message | None:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is not None and (can_id is None or msg.arbitration_id == can_id):
                return msg
        return None

    def drain(self) -> list[can.Message]:
        frames = []
        while (msg := self.bus.recv(timeout=0)) is not None:
            frames.append(msg)
        return frames

    def sdo(self, request: str, timeout: float = 1.0) -> bytes | None:
        self.send(0x600 + NODE, bytes.fromhex(request))
        msg = self.recv(0x580 + NODE, timeout)
        return None if msg is None else bytes(msg.data)

    def nmt(self, command: int) -> None:
        self.send(0x000, bytes([command, NODE]))

    def close(self) -> None:
        self.emu.close()
        self.bus.shutdown()


@pytest.fixture
def wire() -> Iterator[Wire]:
    w = Wire()
    yield w
    w.close()


def wait_state(emu: EncoderEmulator, state: str) -> bool:
    deadline = time.monotonic() + 2.0
    while emu.state != state and time.monotonic() < deadline:
        time.sleep(0.001)
    return emu.state == state


def test_boot_up_then_pre_operational(wire: Wire) -> None:
    boot = wire.recv(0x700 + NODE)
    assert boot is not None and bytes(boot.data) == b"\x00"
    assert wire.emu.state == "PRE-OPERATIONAL"


def test_sdo_expedited_read_and_write_bytes(wire: Wire) -> None:
    assert wire.sdo("4000100000000000") == bytes.fromhex("4300100096010100")  # 0x1000
    assert wire.sdo("2B0062000A000000") == bytes.fromhex("6000620000000000")  # 0x6200 = 10 ms
    assert wire.emu.period_s == 0.01
    wire.emu.set_position(0x123)
    assert wire.sdo("4004600000000000") == bytes.fromhex("4304600023010000")  # 0x6004


def test_event_timer_write_from_hardware_md() -> None:
    w = Wire(variant="event_timer")
    try:
        assert w.sdo("2200180564000000") == bytes.fromhex("6000180500000000")
        assert w.emu.period_s == 0.1
        abort = w.sdo("4000620000000000")  # no 0x6200 in this variant
        assert abort == bytes.fromhex("8000620000000206")  # 0x06020000 object does not exist
    finally:
        w.close()


def test_sdo_aborts_for_read_only_and_out_of_range(wire: Wire) -> None:
    assert wire.sdo("2304600001000000") == bytes.fromhex("8004600002000106")  # read only
    assert wire.sdo("2301600000000000") == bytes.fromhex("8001600032000906")  # 0 < LowLimit
    assert wire.sdo("2301600001200000") == bytes.fromhex("8001600031000906")  # 8193 > HighLimit


def test_tpdo_only_when_operational_at_the_configured_period(wire: Wire) -> None:
    wire.sdo("2B0062000A000000")
    wire.emu.set_position(1000)
    wire.drain()
    wire.clock.advance(0.05)
    assert wire.emu.poll() == 0  # pre-operational
    wire.nmt(0x01)
    assert wait_state(wire.emu, "OPERATIONAL")
    wire.emu.poll()  # first TPDO at once
    wire.clock.advance(0.035)
    wire.emu.poll()  # three more are due: 0.01, 0.02, 0.03 after the first
    frames = [m for m in wire.drain() if m.arbitration_id == 0x180 + NODE]
    assert [bytes(m.data) for m in frames] == [(1000).to_bytes(4, "little")] * 4
    assert [f.time for f in wire.emu.sent if f.kind == "tpdo"] == pytest.approx(
        [0.05, 0.06, 0.07, 0.08]
    )


def test_stopped_node_is_silent_and_reset_boots_again(wire: Wire) -> None:
    wire.sdo("2B0062000A000000")
    wire.nmt(0x02)
    assert wait_state(wire.emu, "STOPPED")
    wire.clock.advance(0.1)
    assert wire.emu.poll() == 0
    assert wire.sdo("4000100000000000", timeout=0.05) is None  # no SDO when stopped
    wire.drain()
    wire.nmt(0x81)  # reset node
    boot = wire.recv(0x700 + NODE)
    assert boot is not None and bytes(boot.data) == b"\x00"
    assert wire.emu.state == "PRE-OPERATIONAL"
    assert wire.emu.period_s is None  # dictionary back to its defaults


def test_nmt_for_another_node_is_ignored(wire: Wire) -> None:
    wire.send(0, bytes([0x01, NODE + 1]))
    wire.sdo("4000100000000000")  # barrier: handled after the NMT frame
    assert wire.emu.state == "PRE-OPERATIONAL"
    wire.send(0, bytes([0x01, 0]))  # 0 = all nodes
    assert wait_state(wire.emu, "OPERATIONAL")


def test_preset_value_sets_the_current_position(wire: Wire) -> None:
    wire.emu.set_position(3000)
    assert wire.sdo("2303600064000000") == bytes.fromhex("6003600000000000")  # preset 100
    assert wire.emu.position == 100
    wire.emu.set_angle(0.0)
    assert wire.emu.position == 0
    wire.emu.restart()  # the preset was not stored (0x1010): a power cycle loses it
    assert wire.emu.position == (0 - (100 - 3000)) % 4096  # the shaft itself did not move


def test_heartbeat_is_produced_by_poll(wire: Wire) -> None:
    assert wire.sdo("2B17100032000000") == bytes.fromhex("6017100000000000")  # 50 ms
    wire.drain()
    wire.emu.poll()
    wire.clock.advance(0.1)
    wire.emu.poll()
    beats = [bytes(m.data) for m in wire.drain() if m.arbitration_id == 0x700 + NODE]
    assert beats == [b"\x7f"] * 3  # pre-operational, at 0, 50, 100 ms


def test_dropout_silences_everything_until_it_ends(wire: Wire) -> None:
    wire.emu.dropout(0.1)
    assert wire.sdo("4000100000000000", timeout=0.05) is None
    wire.clock.advance(0.1)
    assert wire.sdo("4000100000000000") is not None


def test_clock_jump_sends_a_bounded_burst(wire: Wire) -> None:
    wire.sdo("2B00620001000000")  # 1 ms
    wire.nmt(0x01)
    assert wait_state(wire.emu, "OPERATIONAL")
    wire.emu.poll()
    wire.clock.advance(10.0)
    assert wire.emu.poll() == MAX_TPDO_BURST
    assert wire.emu.tpdo_skipped > 0
    assert wire.emu.tpdo_count + wire.emu.tpdo_skipped == pytest.approx(10001, abs=1)


def test_position_and_noise_validation(wire: Wire) -> None:
    with pytest.raises(ValueError, match="outside the range 0-4095"):
        wire.emu.set_position(4096)
    with pytest.raises(ValueError, match="non-negative"):
        wire.emu.set_noise(-1.0)
    with pytest.raises(ValueError, match="dropout duration"):
        wire.emu.dropout(0.0)
    with pytest.raises(ValueError, match="variant"):
        EncoderEmulator(unique_channel(), NODE, clock=ManualClock(), variant="x")  # type: ignore[arg-type]


def test_emcy_only_in_pre_operational_and_operational(wire: Wire) -> None:
    """CiA 301 (hardware.md's NMT states): the EMCY service exists in PRE-OPERATIONAL and
    OPERATIONAL; a STOPPED node sends only its heartbeat and takes NMT commands. An error
    raised while stopped is only in the error register 0x1001, read by SDO once the node is
    pre-operational again."""
    wire.recv(0x700 + NODE)  # boot-up
    assert wire.emu.emergency(0x5000, register=0x81)  # pre-operational: sent
    emcy = wire.recv(0x80 + NODE)
    assert emcy is not None and bytes(emcy.data) == bytes.fromhex("0050810000000000")
    wire.nmt(0x01)
    assert wait_state(wire.emu, "OPERATIONAL")
    assert wire.emu.emergency(0)  # operational: "error reset" sent
    assert wire.recv(0x80 + NODE) is not None

    wire.nmt(0x02)
    assert wait_state(wire.emu, "STOPPED")
    wire.drain()
    assert not wire.emu.emergency(0x4210, register=0x09)  # temperature error while stopped
    assert wire.recv(0x80 + NODE, timeout=0.05) is None
    assert wire.emu.emcy_suppressed == 1
    assert wire.sdo("4001100000000000", timeout=0.05) is None  # and no SDO answer either
    wire.nmt(0x80)
    assert wait_state(wire.emu, "PRE-OPERATIONAL")
    assert wire.recv(0x80 + NODE, timeout=0.05) is None  # not sent late either
    assert wire.sdo("4001100000000000") == bytes.fromhex("4F01100009000000")  # 0x1001 = 0x09


def test_no_emcy_during_a_dropout(wire: Wire) -> None:
    wire.recv(0x700 + NODE)
    wire.emu.dropout(1.0)
    assert not wire.emu.emergency(0x5000)
    assert wire.recv(0x80 + NODE, timeout=0.05) is None
