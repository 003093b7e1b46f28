"""The RehaStim2 emulator's fault injection and observation (a mixin of
`drivers.mock.rehastim2.RehaStim2Emulator`, split out for size; it uses the emulator's state).
ChannelOutput and RecordEntry are the shared ones of `drivers.mock.emulator_base`."""

from __future__ import annotations

from typing import Any

from drivers.mock.emulator_base import ChannelOutput, DeliveredPulse, RecordEntry
from drivers.mock.rehastim2_output import OverwrittenUpdate
from protocols import sciencemode2 as sm2


class EmulatorObservation:
    """The RehaStim2's own fault injection and what its channels deliver (mixin; the wire's
    faults and the record are `drivers.mock.emulator_base.SerialEmulator`'s)."""

    _cond: Any
    _output: Any
    _record: list
    _tx: bytearray
    _lose: dict[int, int]

    # ---- fault injection ------------------------------------------------------------------
    def inject_stimulation_error(self, code: int = sm2.ErrorCode.ELECTRODE) -> None:
        """The device detects an error: it stops, returns to start mode, sends StimulationError."""
        message = sm2.StimulationError(int(code))
        with self._cond:
            self.poll()
            self._event(f"injected stimulation error {code}: {sm2.error_meaning(code)}")
            self._reset_to_start("stimulation error")
            self._send_unsolicited(message)  # at once: an information packet, not an answer

    def inject_busy(self, count: int = 1) -> None:
        """Answer the next `count` stimulation commands (not stop) with -8 busy."""
        with self._cond:
            self._busy = int(count)
            self._event(f"injected busy for {count} command(s)")

    def lose_received(self, command: int = sm2.Command.INIT_ACK, count: int = 1) -> None:
        """The next `count` frames of `command` from the host are lost on the line: the device
        never sees them (no watchdog feed, no answer). For an InitAck this is 5.3's "InitAck
        is not received by RehaStim2": the device repeats Init after InitRepetitionTime."""
        if count < 0:
            raise ValueError(f"count must be >= 0, got {count}")
        with self._cond:
            self._lose[int(command)] = int(count)
            self._event(f"injected: the next {count} {sm2.Command(command).name} frame(s) lost")

    # ---- observation ------------------------------------------------------------------------
    @property
    def stimulating(self) -> bool:
        return self.mode == sm2.StimulationMode.STARTED

    @property
    def pulsing(self) -> bool:
        """The channel list is being processed (pulses at every t1 tick)."""
        with self._cond:
            return self._output.running

    def output(self, now: float | None = None) -> dict[int, ChannelOutput]:
        """Per channel 1-8: what is being delivered now, i.e. the parameters of the last t1
        tick while the list runs (inactive channels report zeros)."""
        with self._cond:
            self.poll(now)
            out = {}
            running = self._output.running
            for ch in sm2.CHANNELS:
                p = self._output.in_force.get(ch) if running else None
                if p is None:
                    out[ch] = ChannelOutput(ch, False, 0, 0)
                else:
                    out[ch] = ChannelOutput(ch, True, p.pulse_width_us, p.current_mA, p.mode)
            return out

    @property
    def delivered_pulses(self) -> list[DeliveredPulse]:
        """Every pulse really generated, oldest first (the last RECORD_LIMIT)."""
        with self._cond:
            return list(self._output.delivered)

    @property
    def overwritten_updates(self) -> list[OverwrittenUpdate]:
        """Updates replaced before any pulse used them (1.3: sent faster than t1)."""
        with self._cond:
            return list(self._output.overwritten)

    def answers(self, result: int | None = None) -> list[RecordEntry]:
        """Answers sent (optionally only those with `result`)."""
        return [
            e
            for e in self.sent()
            if e.command in sm2.COMMAND_FOR_ACK
            if result is None or getattr(e.message, "result", None) == result
        ]
