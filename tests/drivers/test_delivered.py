"""What `RehaStim2.delivered()` means, pinned against the emulator (ScienceMode2 v1.24 1.3,
2.3, 4.2 StartChannelListModeAck).

The ack says the device "sent new parameters to stimulation units"; it carries no tick or pulse
count, and no command reports the t1 phase. So the driver reports the newest acknowledged update
as in force, and an update the device overwrote within one t1 window (two executions less than
t1 apart although sent t1 apart: 10-24 ms execution latency) is reported for the samples
between its ack and the next one although no pulse used it. These tests show it happens, that
it stays inside one t1 window, and that an update not replaced within t1 is really delivered.
"""

from __future__ import annotations

import itertools

import drivers.mock  # noqa: F401  (registers mock-rehastim2://)
from drivers.base import ChannelStimulation, ManualClock
from drivers.mock.emulator_base import Latency
from drivers.mock.rehastim2 import create_emulator, remove_emulator
from drivers.rehastim2 import RehaStim2

_names = itertools.count()
T1 = 0.040  # 25 Hz


def _session(latency: Latency, seconds: float = 4.0) -> tuple[list, list, list]:
    """A 10 ms loop asking a new pulse width every sample (each width once: 100-499 us);
    (time, delivered pw) per sample, the pulses the emulator generated, the updates it
    overwrote."""
    clock = ManualClock(20.0)
    name = f"delivered-{next(_names)}"
    emulator = create_emulator(name, clock=clock, latency=latency)
    drv = RehaStim2(f"mock-rehastim2://{name}", clock)
    try:
        drv.connect()
        drv.configure([1], 25)
        drv.arm()
        seen = []
        for k in range(round(seconds / 0.01)):
            drv.update([ChannelStimulation(1, 100 + k, 20)])
            clock.advance(0.01)
            emulator.poll()
            drv.service()
            (now,) = drv.delivered() or [None]
            seen.append((clock.now(), now.pulse_width_us))
        return seen, emulator.delivered_pulses, emulator.overwritten_updates
    finally:
        drv.close()
        remove_emulator(name)


def test_an_overwritten_update_is_reported_as_delivered_within_one_t1_window() -> None:
    seen, pulses, lost = _session(Latency(seed=3))  # the vendor's latency figures
    by_update = [u for u in lost if u.replaced_by.startswith("update")]
    assert by_update, "with 10-24 ms jitter some updates sent t1 apart share a t1 window"
    generated = {p.pulse_width_us for p in pulses}
    reported = 0
    for update in by_update:
        pw = update.pulses[0].pulse_width_us
        assert pw not in generated  # overwritten: no pulse ever had it
        times = [t for t, w in seen if w == pw]
        if times:  # delivered() said `pw` (the driver cannot know): for less than one t1
            reported += 1
            assert max(times) - min(times) < T1
    assert reported, "some overwritten value was reported by delivered()"


def test_without_jitter_every_acknowledged_update_is_really_delivered() -> None:
    # A fixed execution latency keeps executions exactly as far apart as the sends (>= t1):
    # each acknowledged update is used by the next tick, so what delivered() reports is a
    # pulse within one t1 (the samples of the last t1 have no tick yet).
    seen, pulses, lost = _session(Latency.fixed(0.015), seconds=3.0)
    assert lost == []
    end = seen[-1][0]
    for t, w in seen:
        if w and t < end - T1:
            assert any(p.pulse_width_us == w and p.time <= t + T1 for p in pulses), (t, w)
