"""How the RehaStim2 driver sends and waits: the send lock, Figure 4's planned mode, the paced
update, blocking commands that wait on the driver's clock, and the keep-alive step.

A mixin of `drivers.rehastim2.RehaStim2` (split out for size); it uses the driver's state. The
send lock is taken through the fault reporter (`_sending`, drivers.serial_stimulator), so
on_fault runs only after its release.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from drivers.base import ManualClock
from drivers.rehastim2_answers import RETRY, WAITED
from drivers.rehastim2_faults import (
    RehaStim2Fault,
    StimulatorTimeout,
)
from protocols import sciencemode2 as sm2

MANUAL_WAIT_STEP_S = 0.001  # simulated time let pass per step of a blocking wait
MODE = sm2.StimulationMode
CMD = sm2.Command


class Sending:
    """Sending, waiting and the keep-alive of the RehaStim2 driver (mixin)."""

    _state: Any
    _send_lock: Any
    _service_lock: Any
    _reporter: Any
    _link: Any
    _stop_again: bool
    _sending: Callable[[], Any]  # drivers.serial_stimulator.SerialStimulator
    clock: Any

    # ---- sending and waiting ---------------------------------------------------------------
    def _send(self, message: Any, info: object = None) -> int:
        """Write a command (caller holds _send_lock); the planned mode follows Figure 4."""
        cmd = int(message.COMMAND)
        with self._state:
            if cmd != CMD.GET_STIMULATION_MODE:
                planned = self._planned
                self._planned = None if planned is None else sm2.next_stimulation_mode(planned, cmd)
                if cmd == CMD.STOP_CHANNEL_LIST_MODE:
                    self._planned = MODE.START
            self._done.pop(self._link.next_packet, None)  # a stale outcome of a wrapped number
        pkt = self._link.send(message, expect=sm2.ACK_FOR[cmd], info=info)
        with self._state:
            self.max_outstanding = max(self.max_outstanding, len(self._link.in_flight))
        return pkt

    def _flush(self, now: float) -> None:
        """Send the newest wanted value if it changed, t1 has passed and a slot is free."""
        with self._sending():
            with self._state:
                wanted = self._wanted
                if not self._armed or wanted is None or wanted == self._sent:
                    return
                t1 = sm2.main_time_ms(self.main_time_code) / 1000.0
                last = self._last_update_at
                if last is not None and now - last < t1 - 1e-9:
                    return
                if len(self._link.in_flight) >= self.max_in_flight:
                    return
                self._sent, self._last_update_at = wanted, now
                self.updates_sent += 1
            self._send(sm2.StartChannelListMode(wanted), info=wanted)

    def _arm_values(self) -> None:
        with self._state:
            self._armed = True
            self._wanted = self._sent = self._last_update_at = None

    def _disarm(self) -> None:
        with self._state:
            self._armed = False
            self._wanted = None

    def _stop_in_flight(self) -> int | None:
        stops = [f.pkt for f in self._link.in_flight if f.command == CMD.STOP_CHANNEL_LIST_MODE]
        return stops[-1] if stops else None

    def _command(self, message: Any) -> object:
        """Send and wait for the ack (configure's commands); a stop answered -1 (transfer
        error) is sent again (bounded: rehastim2_answers.MAX_TRANSFER_RETRIES)."""
        while True:
            with self._sending():
                pkt = self._send(message, WAITED)
            answer = self._await(pkt, int(message.COMMAND))
            if answer is not RETRY:
                return answer

    def _await(self, pkt: int, command: int) -> object:
        """The answer to `pkt` (its checks done by _on_answer); raises its fault otherwise."""
        ok = self._wait(lambda: pkt in self._done, self.answer_timeout * 1.5)
        with self._state:
            answer = self._done.pop(pkt, None)
        if not ok:
            fault = StimulatorTimeout(command, pkt, self.answer_timeout)
            self._reporter.report(fault, pending=False)
            raise fault
        if isinstance(answer, RehaStim2Fault):  # reported (not pending) by _on_answer/_on_timeout
            raise answer.with_traceback(None)
        return answer

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        """Pump input until `done()` or `timeout` s of driver clock; a ManualClock is advanced
        (simulated time passes while the driver waits)."""
        manual = isinstance(self.clock, ManualClock)
        deadline = self.clock.now() + timeout
        while True:
            self._link.raise_if_dead()
            now = self.clock.now()
            self._io(now, wait=not manual)
            if done():
                return True
            if now >= deadline:
                return False
            if manual:
                self.clock.advance(MANUAL_WAIT_STEP_S)  # type: ignore[attr-defined]

    def _io(self, now: float, wait: bool = False) -> None:
        """Read what arrived (answers are checked as they come), then check timeouts."""
        self._link.pump(block=wait)
        while self._link.pump(block=False):
            pass
        for flight in self._link.overdue(now, self.answer_timeout):
            self._on_timeout(flight)

    # ---- keep-alive ---------------------------------------------------------------------------
    def _service(self, now: float) -> None:
        with self._service_lock:
            if self._link.dead is not None or self._closed or self._handshaking:
                return
            self._io(now)
            if self._stop_again and self._stop_in_flight() is None:
                with self._sending():  # an e-stop answered -1 (transfer error): again (5.3)
                    self._stop_again = False
                    self._send(sm2.StopChannelListMode())
            self._flush(now)
            due = now - self._link.last_tx >= self.keepalive_interval
            if due and len(self._link.in_flight) < self.max_in_flight:
                with self._sending():
                    self._send(sm2.GetStimulationMode())
