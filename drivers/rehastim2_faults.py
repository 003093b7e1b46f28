"""Typed faults of the RehaStim2 driver (all `drivers.base.StimulatorFault`)."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Iterator

from drivers.base import Clock, FaultCallback, StimulatorFault
from protocols import sciencemode2 as sm2

log = logging.getLogger("drivers.rehastim2")


class RehaStim2Fault(StimulatorFault):
    """Base of every RehaStim2 fault. `time` is the driver clock when it was detected."""

    time: float | None = None


class StimulatorNack(RehaStim2Fault):
    """The device answered a command with a negative result (see protocols Result)."""

    def __init__(self, command: int, packet_number: int, result: int) -> None:
        name = _command_name(command)
        super().__init__(
            f"{name} (packet {packet_number}) refused: result {result} "
            f"({sm2.result_meaning(result)})"
        )
        self.command, self.packet_number, self.result = command, packet_number, result


class StimulatorTimeout(RehaStim2Fault):
    """No answer to a command within the answer timeout."""

    def __init__(self, command: int, packet_number: int, timeout_s: float) -> None:
        super().__init__(
            f"no answer to {_command_name(command)} (packet {packet_number}) "
            f"within {timeout_s * 1000:.0f} ms"
        )
        self.command, self.packet_number, self.timeout_s = command, packet_number, timeout_s


class StimulationErrorFault(RehaStim2Fault):
    """The device reported a StimulationError; it has stopped and is back in start mode."""

    def __init__(self, code: int) -> None:
        super().__init__(f"device stimulation error {code}: {sm2.error_meaning(code)}")
        self.code = code


class StimulatorLinkLost(RehaStim2Fault):
    """The serial port vanished or failed (USB pulled, device off). Persistent: every later call
    raises it. The device's own watchdog stops stimulation within 1.2 s of the last packet."""


class StimulatorReset(RehaStim2Fault):
    """The device sent Init again: its watchdog expired or it restarted; stimulation stopped.
    The driver has answered the Init; configure() again before update()."""


class StimulatorProtocolError(RehaStim2Fault):
    """An answer that does not fit: unknown command, malformed payload, incompatible version,
    or a stimulation mode other than the one the driver expects."""


class StimulatorDisarmed(RehaStim2Fault):
    """An update after a stop or e-stop, before the driver was re-armed (configure() or arm()
    at the start of a trial): refused, nothing sent. Defence in depth behind the session."""


class StimulatorUsageError(RuntimeError):
    """A call the driver's state does not allow (not connected, closed): a programming error."""


def _command_name(command: int) -> str:
    try:
        return sm2.Command(command).name
    except ValueError:
        return f"command {command}"


class FaultReporter:
    """Records faults, passes each to the `on_fault` callback and keeps the asynchronous ones
    for the caller's next call (`raise_pending`).

    Callbacks never run while the reporting thread holds one of the driver's I/O locks (taken
    through `holding`): they are queued and run as soon as the last lock is released, so a
    callback may call `stop()` without deadlocking.
    """

    def __init__(self, clock: Clock, callback: Callable[[], FaultCallback | None]) -> None:
        self._clock = clock
        self._callback = callback
        self._lock = threading.Lock()
        self._history: list[RehaStim2Fault] = []
        self._pending: list[RehaStim2Fault] = []
        self._unnotified: list[RehaStim2Fault] = []
        self._tls = threading.local()  # .depth: I/O locks this thread holds

    @contextlib.contextmanager
    def holding(self, lock: threading.Lock) -> Iterator[None]:
        try:
            with lock:
                self._tls.depth = getattr(self._tls, "depth", 0) + 1
                try:
                    yield
                finally:
                    self._tls.depth -= 1
        finally:
            if not self._tls.depth:
                self._notify()

    def report(self, fault: RehaStim2Fault, pending: bool) -> None:
        """Record `fault`; `pending`: also raise it on the caller's next call."""
        fault.time = self._clock.now()
        with self._lock:
            self._history.append(fault)
            self._unnotified.append(fault)
            if pending:
                self._pending.append(fault)
        log.warning("RehaStim2 fault: %s", fault)
        if not getattr(self._tls, "depth", 0):
            self._notify()

    def raise_pending(self) -> None:
        """Raise the oldest pending fault (and forget the others: on_fault had them all)."""
        with self._lock:
            if not self._pending:
                return
            fault = self._pending[0]
            self._pending.clear()
        raise fault.with_traceback(None)

    @property
    def has_pending(self) -> bool:
        with self._lock:
            return bool(self._pending)

    @property
    def history(self) -> list[RehaStim2Fault]:
        with self._lock:
            return list(self._history)

    def _notify(self) -> None:
        with self._lock:
            faults, self._unnotified = self._unnotified, []
        callback = self._callback()
        for fault in faults:
            if callback is not None:
                try:
                    callback(fault)
                except Exception:
                    log.exception("on_fault callback raised")
