"""The RehaStim2 emulator's timing: answer latency and the pulse generator of the channel list.

Vendor figures (ScienceMode2 v1.24 section 2.3, Table 7; docs/spec/vendor): the device answers a
command within MaxResponseTime = 100 ms, on average in under 20 ms, and executes stimulation
commands with a latency of 10-24 ms. `Latency` (drivers.mock.emulator_base) draws one delay per
answer from that: uniform in 10-24 ms, and with a small probability (the tail) uniform in
24-100 ms. Answers leave in the
order their commands arrived (a later answer never overtakes an earlier one).

Section 1.3: the continuous channel list is processed every main interval t1, and an update sent
faster than t1 "might be skipped, because the parameters are overwritten before the stimulation
is executed". `PulseGenerator` models exactly that: an executed command changes the parameters,
each t1 tick delivers the parameters in force at that instant, and parameters replaced before
any tick used them are recorded as overwritten.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.mock.emulator_base import (
    DeliveredPulse,
    PulseRecord,
)
from protocols import sciencemode2 as sm2


@dataclass(frozen=True)
class OverwrittenUpdate:
    """An update whose parameters were replaced (or stopped) before any pulse used them."""

    time: float  # when it was replaced
    packet_number: int
    pulses: tuple[sm2.ChannelPulse, ...]
    replaced_by: str  # "update <pkt>" | "stop" | "stimulation error" | "watchdog"


class PulseGenerator:
    """The channel list being processed: parameters in force and the t1 ticks that use them."""

    def __init__(self) -> None:
        self.running = False
        self.channels: tuple[int, ...] = ()
        self.t1_s = 0.0
        self.next_tick: float | None = None
        self._params: tuple[int, dict[int, sm2.ChannelPulse]] | None = None  # pkt, pulses
        self._used = True  # the current parameters were delivered at least once
        self.in_force: dict[int, sm2.ChannelPulse] = {}  # as of the last tick
        self.record = PulseRecord()
        self.delivered = self.record.delivered
        self.overwritten: list[OverwrittenUpdate] = self.record.overwritten

    def apply(self, now: float, pkt: int, channels: tuple[int, ...], t1_s: float,
              pulses: tuple[sm2.ChannelPulse, ...]) -> None:  # fmt: skip
        """An executed StartChannelListMode: start the list (first pulse now) or update it.
        t1_s 0 is the one-shot mode (1.3, OSCLM): each start/update processes the list once."""
        self._replace(now, f"update {pkt}")
        self._params, self._used = (pkt, dict(zip(channels, pulses, strict=True))), False
        if not self.running or t1_s <= 0:
            self.running, self.channels, self.t1_s = True, channels, t1_s
            self.next_tick = now

    def halt(self, now: float, why: str) -> None:
        """Stop, a stimulation error or the watchdog: no pulse from now on."""
        self._replace(now, why)
        self.running, self.next_tick, self._params = False, None, None
        self.in_force = {}

    def _replace(self, now: float, why: str) -> None:
        if self._params is not None and not self._used:
            pkt, pulses = self._params
            self.overwritten.append(OverwrittenUpdate(now, pkt, tuple(pulses.values()), why))

    def tick(self) -> None:
        """Deliver the pulses of the tick at `next_tick` with the parameters in force."""
        assert self.running and self.next_tick is not None and self._params is not None
        now = self.next_tick
        pkt, pulses = self._params
        for ch, p in pulses.items():
            pulse = DeliveredPulse(now, ch, p.pulse_width_us, p.current_mA, p.mode, pkt)
            self.delivered.append(pulse)
        self.in_force, self._used = dict(pulses), True
        self.next_tick = now + self.t1_s
        if self.t1_s <= 0:  # one-shot: nothing more until the next start/update
            self.running, self.next_tick, self.in_force = False, None, {}
