"""CanEncoder against the encoder emulator on python-can's virtual bus.

Each test has its own virtual channel. Simulated tests use a ManualClock and the driver's polled
mode, so every sample is deterministic; one test exercises the threaded real-time mode.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import pytest

from drivers.base import ManualClock
from drivers.can_encoder import CanEncoder
from drivers.errors import (
    CanLinkError,
    DeviceFault,
    EncoderConfigError,
    EncoderEmergency,
    EncoderNotResponding,
    EncoderRestarted,
    SensorFault,
)
from drivers.mock.encoder import GARBAGE_KINDS, EncoderEmulator, unique_channel
from tests.drivers.wait import wait_for

NODE = 7
PERIOD = 0.01
COUNT = 2 * math.pi / 4096


@dataclass
class Rig:
    clock: ManualClock
    emulator: EncoderEmulator
    encoder: CanEncoder
    faults: list[DeviceFault]

    def step(self, n: int = 1, dt: float = PERIOD) -> None:
        """Advance time, let the emulator send what is due, let the driver take it in."""
        for _ in range(n):
            self.clock.advance(dt)
            self.emulator.poll()
            self.encoder.poll()


def wait_until(condition: Callable[[], bool]) -> bool:
    return wait_for(condition, timeout=2.0, poll_s=0.002)


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(variant: str = "cyclic_timer", start: bool = True, **driver_kwargs: object) -> Rig:
        channel = unique_channel("test-encoder")
        clock = ManualClock()
        emulator = EncoderEmulator(channel, NODE, clock=clock, variant=variant)  # type: ignore[arg-type]
        faults: list[DeviceFault] = []
        encoder = CanEncoder(
            NODE,
            interface="virtual",
            channel=channel,
            clock=clock,
            threaded=False,
            on_fault=faults.append,
            **driver_kwargs,  # type: ignore[arg-type]
        )
        rig = Rig(clock, emulator, encoder, faults)
        made.append(rig)
        if start:
            encoder.start(PERIOD)
        return rig

    yield make
    for rig in made:
        rig.encoder.close()
        rig.emulator.close()


def test_start_configures_the_period_by_sdo_and_starts_the_node(make_rig) -> None:
    rig = make_rig(start=False)
    assert rig.emulator.state == "PRE-OPERATIONAL"
    assert rig.emulator.period_s is None  # power-on default 0: no cyclic TPDO
    rig.encoder.start(PERIOD)
    assert rig.emulator.state == "OPERATIONAL"
    assert rig.emulator.period_s == PERIOD
    assert rig.encoder.timer_object == "0x6200"
    assert rig.encoder.units_per_rev == 4096
    rig.step(10)
    tpdo_times = [f.time for f in rig.emulator.sent if f.kind == "tpdo"]
    assert len(tpdo_times) == 10
    assert all(b - a == pytest.approx(PERIOD) for a, b in itertools.pairwise(tpdo_times))
    assert rig.encoder.stats.samples == 10
    assert rig.faults == []


def test_angle_and_timestamp_of_the_latest_sample(make_rig) -> None:
    rig = make_rig()
    assert rig.encoder.latest() is None
    rig.emulator.set_angle(1.0)
    rig.step()
    sample = rig.encoder.latest()
    assert sample is not None
    assert sample.angle_rad == pytest.approx(1.0, abs=COUNT / 2)
    assert sample.timestamp == rig.clock.now()
    assert rig.encoder.latest_position() == round(1.0 / COUNT)
    rig.emulator.set_angle(2.5)
    rig.step()
    assert rig.encoder.latest().angle_rad == pytest.approx(2.5, abs=COUNT / 2)


def test_wrap_around_through_the_encoder_zero_is_continuous(make_rig) -> None:
    rig = make_rig(zero_offset_rad=-0.2)
    angles = []
    for position in [4080, 4090, 4095, 0, 3, 20]:
        rig.emulator.set_position(position)
        rig.step()
        angles.append(rig.encoder.latest().angle_rad)
    steps = [b - a for a, b in itertools.pairwise(angles)]
    assert all(0 < s < 20 * COUNT for s in steps), steps
    assert angles[3] == pytest.approx(0.2)  # position 0 reads minus the offset


def test_zero_offset_and_calibration(make_rig) -> None:
    rig = make_rig(zero_offset_rad=math.pi / 2)
    rig.emulator.set_angle(math.pi / 2 + 0.3)
    rig.step()
    assert rig.encoder.latest().angle_rad == pytest.approx(0.3, abs=COUNT)
    offset = rig.encoder.calibrate_zero(angle_rad=0.0)  # the arm is now at the reference posture
    assert offset == pytest.approx(math.pi / 2 + 0.3, abs=COUNT)
    rig.emulator.set_angle(math.pi / 2 + 0.5)
    rig.step()
    assert rig.encoder.latest().angle_rad == pytest.approx(0.2, abs=COUNT)


def test_stale_when_no_sample_arrives_in_time(make_rig) -> None:
    rig = make_rig()
    assert rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)  # no sample yet
    rig.step()
    now = rig.clock.now()
    assert not rig.encoder.is_stale(now, 2 * PERIOD)
    rig.clock.advance(3 * PERIOD)  # the emulator is not polled: nothing is sent
    rig.encoder.poll()
    assert rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)


def test_garbage_frames_are_counted_and_ignored(make_rig) -> None:
    rig = make_rig()
    rig.emulator.set_position(1000)
    rig.step()
    good = rig.encoder.latest()
    rig.emulator.inject_garbage()
    rig.encoder.poll()
    assert rig.encoder.latest() == good  # no garbage became a sample
    stats = rig.encoder.stats
    assert stats.malformed == 5  # empty, short and long TPDO, 2-byte heartbeat, short EMCY
    assert stats.error_frames == 1 and stats.remote_frames == 1
    assert stats.ignored == 7
    assert stats.restarts == 0  # the 2-byte heartbeat starting with 00 is not a boot-up
    assert rig.faults == []
    rig.step()
    assert rig.encoder.latest().timestamp == rig.clock.now()
    assert rig.encoder.latest_position() == 1000


def test_unknown_garbage_kind_is_a_clear_error(make_rig) -> None:
    rig = make_rig(start=False)
    with pytest.raises(ValueError, match="unknown garbage kind 'bogus'"):
        rig.emulator.inject_garbage(("bogus",))
    assert "short_tpdo" in GARBAGE_KINDS


def test_node_restart_is_reconfigured_restarted_and_reported(make_rig) -> None:
    rig = make_rig()
    rig.step(3)
    rig.emulator.restart()  # power cycle: dictionary back to defaults, boot-up sent
    assert rig.emulator.period_s is None
    with pytest.raises(EncoderRestarted) as caught:
        rig.encoder.poll()
    assert caught.value.recovered
    assert rig.faults == [caught.value]
    assert isinstance(caught.value, SensorFault)
    assert rig.emulator.state == "OPERATIONAL"
    assert rig.emulator.period_s == PERIOD
    assert rig.encoder.stats.restarts == 1
    rig.emulator.set_angle(0.7)
    rig.step()  # raised once only; samples flow again
    assert rig.encoder.latest().angle_rad == pytest.approx(0.7, abs=COUNT)


def test_restart_with_down_time_is_stale_then_recovers(make_rig) -> None:
    rig = make_rig()
    rig.step()
    rig.emulator.restart(down_s=0.05)
    rig.step(4)
    assert rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)
    with pytest.raises(EncoderRestarted):
        rig.step()
    rig.step()
    assert not rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)


def test_dropout_makes_the_sensor_stale_and_it_recovers(make_rig) -> None:
    rig = make_rig()
    rig.step(2)
    before = rig.emulator.tpdo_count
    rig.emulator.dropout(0.1)
    rig.step(5)
    assert rig.emulator.tpdo_count == before
    assert rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)
    rig.step(6)
    assert not rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)
    # no backlog burst after the dropout: one TPDO per period again
    assert rig.emulator.tpdo_count - before <= 2
    assert rig.faults == []


def test_event_timer_fallback_for_an_encoder_without_0x6200(make_rig) -> None:
    rig = make_rig(variant="event_timer")
    assert rig.encoder.timer_object == "0x1800 sub 5"
    assert rig.emulator.period_s == PERIOD
    rig.step(2)
    assert rig.encoder.stats.samples == 2


def test_cyclic_timer_only_fails_on_an_encoder_without_0x6200(make_rig) -> None:
    rig = make_rig(variant="event_timer", start=False, timer="cyclic_timer")
    with pytest.raises(EncoderConfigError, match="refused SDO write 0x6200"):
        rig.encoder.start(PERIOD)


def test_event_timer_can_be_chosen_explicitly(make_rig) -> None:
    rig = make_rig(timer="event_timer")
    assert rig.encoder.timer_object == "0x1800 sub 5"
    assert rig.emulator.period_s is None  # this emulator variant counts 0x6200 only


def test_units_per_rev_mismatch_is_a_config_error(make_rig) -> None:
    rig = make_rig(start=False, expected_units_per_rev=8192)
    with pytest.raises(EncoderConfigError, match="4096 units per revolution, expected 8192"):
        rig.encoder.start(PERIOD)


def test_missing_node_is_not_responding() -> None:
    channel = unique_channel("test-encoder")
    with (
        CanEncoder(
            NODE, interface="virtual", channel=channel, threaded=False, sdo_timeout_s=0.02
        ) as encoder,
        pytest.raises(EncoderNotResponding, match="did not answer SDO 0x1000"),
    ):
        encoder.start(PERIOD)


def test_stopped_node_after_close_sends_nothing(make_rig) -> None:
    rig = make_rig()
    rig.step()
    rig.encoder.close()
    assert wait_until(lambda: rig.emulator.state == "STOPPED")
    sent = rig.emulator.tpdo_count
    rig.clock.advance(0.1)
    rig.emulator.poll()
    assert rig.emulator.tpdo_count == sent


def test_lost_bus_is_a_link_fault_on_every_call() -> None:
    channel = unique_channel("test-encoder")
    clock = ManualClock()
    bus = can.Bus(interface="virtual", channel=channel)
    faults: list[DeviceFault] = []
    with EncoderEmulator(channel, NODE, clock=clock) as emulator:
        encoder = CanEncoder(NODE, bus=bus, clock=clock, threaded=False, on_fault=faults.append)
        encoder.start(PERIOD)
        clock.advance(PERIOD)
        emulator.poll()
        bus.shutdown()  # the interface disappears under the driver
        with pytest.raises(CanLinkError):
            encoder.poll()
        with pytest.raises(CanLinkError):
            encoder.latest()
        assert len(faults) == 1
        encoder.close()


def test_fault_callback_errors_do_not_lose_the_fault(make_rig) -> None:
    def broken(fault: DeviceFault) -> None:
        raise RuntimeError("callback bug")

    rig = make_rig()
    rig.encoder.on_fault = broken
    rig.emulator.restart()
    with pytest.raises(EncoderRestarted):
        rig.encoder.poll()


def test_noise_stays_within_a_few_counts(make_rig) -> None:
    rig = make_rig()
    rig.emulator.set_noise(1.0)
    rig.emulator.set_angle(1.0)
    angles = []
    for _ in range(30):
        rig.step()
        angles.append(rig.encoder.latest().angle_rad)
    assert len(set(angles)) > 1
    assert all(abs(a - 1.0) < 6 * COUNT for a in angles)


def test_threaded_real_time_mode() -> None:
    channel = unique_channel("test-encoder")
    faults: list[DeviceFault] = []
    with (
        EncoderEmulator(channel, NODE) as emulator,
        CanEncoder(NODE, interface="virtual", channel=channel, on_fault=faults.append) as encoder,
    ):
        emulator.set_angle(-0.5)
        encoder.start(0.005)
        assert wait_until(lambda: encoder.latest() is not None)
        assert encoder.latest().angle_rad == pytest.approx(-0.5, abs=COUNT)
        emulator.restart()
        assert wait_until(lambda: len(faults) == 1)
        assert isinstance(faults[0], EncoderRestarted) and faults[0].recovered
        with pytest.raises(EncoderRestarted):
            encoder.latest()
        emulator.set_angle(0.25)
        assert wait_until(lambda: abs(encoder.latest().angle_rad - 0.25) < COUNT)


def test_emergency_is_a_fault_and_error_reset_is_not(make_rig) -> None:
    rig = make_rig()
    rig.emulator.emergency(0x5000, register=0x81)
    with pytest.raises(EncoderEmergency, match=r"0x5000 \(Device Hardware\)") as caught:
        rig.encoder.poll()
    assert (caught.value.code, caught.value.register) == (0x5000, 0x81)
    assert rig.faults == [caught.value]
    rig.emulator.emergency(0)  # error reset
    rig.encoder.poll()
    assert rig.encoder.stats.emergencies == 2 and len(rig.faults) == 1
    rig.encoder.stats.malformed = 0
    rig.emulator.inject_garbage(("short_emcy",))
    rig.encoder.poll()
    assert rig.encoder.stats.malformed == 1 and len(rig.faults) == 1


def test_latest_processes_received_frames_in_polled_mode(make_rig) -> None:
    rig = make_rig()
    rig.emulator.set_angle(1.5)
    rig.clock.advance(PERIOD)
    rig.emulator.poll()
    sample = rig.encoder.latest()  # no explicit poll: a plain AngleSensor user
    assert sample is not None and sample.angle_rad == pytest.approx(1.5, abs=COUNT)
    assert not rig.encoder.is_stale(rig.clock.now(), 2 * PERIOD)


def test_an_sdo_answer_lost_once_is_asked_again_not_a_failed_start(make_rig) -> None:
    """CiA 301: a client aborts a transfer unanswered in time (abort code 0x05040000, SDO
    protocol timed out); before it does, the driver sends the (expedited, so repeatable)
    request again, `sdo_retries` times: one answer lost to a busy host or bus does not fail
    the start. Without retries it does."""
    for retries, starts in ((2, True), (0, False)):
        rig = make_rig(start=False, sdo_timeout_s=0.05, sdo_retries=retries)
        emulator, lost = rig.emulator, []
        answer = emulator._on_sdo_request

        def once_lost(can_id, data, timestamp, answer=answer, lost=lost):
            if not lost:  # the first request of the start goes unanswered
                lost.append(bytes(data))
                return
            answer(can_id, data, timestamp)

        emulator._network.unsubscribe(emulator._node.sdo.rx_cobid, answer)
        emulator._network.subscribe(emulator._node.sdo.rx_cobid, once_lost)
        if starts:
            rig.encoder.start(PERIOD)
            assert lost and emulator.state == "OPERATIONAL"
        else:
            with pytest.raises(EncoderNotResponding):
                rig.encoder.start(PERIOD)
