"""The RehaStim2 emulator's fault injection and observation (a mixin of
`drivers.mock.rehastim2.RehaStim2Emulator`, split out for size; it uses the emulator's state)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from drivers.mock.rehastim2_output import DeliveredPulse, OverwrittenUpdate
from protocols import sciencemode2 as sm2


@dataclass(frozen=True)
class ChannelOutput:
    """What one channel is delivering right now."""

    channel: int
    active: bool
    pulse_width_us: int
    current_mA: int
    mode: int = 0


@dataclass(frozen=True)
class RecordEntry:
    """One line of the emulator's record. direction: "rx" = host -> device, "tx" = device ->
    host, "event" = a state change or injected fault (then only `note` is meaningful)."""

    time: float
    direction: str
    packet_number: int | None
    command: int | None
    message: object | None
    raw: bytes
    note: str = ""


class EmulatorObservation:
    """Fault injection (`inject_*`, `disconnect`, `drop_answers`) and the record (mixin)."""

    _cond: Any
    _output: Any
    _record: list
    _tx: bytearray

    # ---- fault injection ------------------------------------------------------------------
    def inject_stimulation_error(self, code: int = sm2.ErrorCode.ELECTRODE) -> None:
        """The device detects an error: it stops, returns to start mode, sends StimulationError."""
        message = sm2.StimulationError(int(code))
        with self._cond:
            self.poll()
            self._event(f"injected stimulation error {code}: {sm2.error_meaning(code)}")
            self._reset_to_start("stimulation error")
            self._send_unsolicited(message)  # at once: an information packet, not an answer

    def disconnect(self) -> None:
        """The port vanishes (USB pulled): host reads/writes raise SerialException."""
        with self._cond:
            self._disconnected = True
            self._event("injected disconnect: port vanished")
            self._cond.notify_all()

    def reconnect(self) -> None:
        with self._cond:
            self._disconnected = False
            self._tx.clear()
            self._decoder.reset()
            self._event("port reappeared")

    def drop_answers(self, enabled: bool = True) -> None:
        """While enabled, everything the device sends is lost (it still executes commands)."""
        with self._cond:
            self._drop_answers = enabled
            self._event(f"drop_answers {'on' if enabled else 'off'}")

    def inject_busy(self, count: int = 1) -> None:
        """Answer the next `count` stimulation commands (not stop) with -8 busy."""
        with self._cond:
            self._busy = int(count)
            self._event(f"injected busy for {count} command(s)")

    def inject_bytes(self, raw: bytes) -> None:
        """Put raw bytes (garbage, partial frames) on the line towards the host."""
        with self._cond:
            self._tx += raw
            self._log("tx", None, None, None, bytes(raw), "injected bytes")
            self._cond.notify_all()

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

    @property
    def record(self) -> list[RecordEntry]:
        with self._cond:
            return list(self._record)

    def received(self, command: int | None = None) -> list[RecordEntry]:
        """Frames received with a good CRC (optionally only those of one command)."""
        return [
            e
            for e in self.record
            if e.direction == "rx" and e.note not in sm2.DROP_REASONS
            if command is None or e.command == command
        ]

    def sent(self, command: int | None = None) -> list[RecordEntry]:
        return [
            e
            for e in self.record
            if e.direction == "tx" and e.command is not None and not e.note
            if command is None or e.command == command
        ]

    def events(self) -> list[str]:
        return [e.note for e in self.record if e.direction == "event"]
