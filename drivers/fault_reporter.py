"""How a stimulator driver hands its faults on: one `FaultReporter` for every driver.

A fault is found in many places: in the caller's own blocking command, in an answer read by the
keep-alive step, in an unsolicited frame, in a write that hits a vanished port. Wherever it is
found the reporter records it, passes it to the driver's `on_fault` listener, and (when the
fault is asynchronous) keeps it for the caller's next call (`raise_pending`), so no fault is
lost in a thread.

The listener must never run while the reporting thread holds one of the driver's locks: a
listener that stops the device (the session's e-stop path) would wait for an ack that only a
reader holding the read lock could deliver, or take the send lock in an order the driver never
uses. So a driver takes each such lock through `holding(lock)`: faults reported inside are
queued, and the queue is handed to the listener as soon as this thread holds none of them any
more, also when the body raises. Faults reported with no lock held reach the listener at once.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from drivers.base import Clock, FaultCallback
from drivers.errors import StimulatorFault

F = TypeVar("F", bound=StimulatorFault)


class FaultReporter(Generic[F]):
    """Records faults, passes each to the listener `callback()` returns (read at notify time,
    so the driver's `on_fault` may be set after construction) and keeps the pending ones.
    `device` names the driver in the log line ("RehaStim2 fault: ...")."""

    def __init__(
        self,
        clock: Clock,
        callback: Callable[[], FaultCallback | None],
        *,
        device: str = "stimulator",
        logger: logging.Logger | None = None,
    ) -> None:
        self._clock = clock
        self._callback = callback
        self._device = device
        self._log = logger if logger is not None else logging.getLogger("drivers")
        self._lock = threading.Lock()  # the lists only; never held while a listener runs
        self._history: list[F] = []
        self._pending: list[F] = []
        self._unnotified: list[F] = []
        self._tls = threading.local()  # .depth: how many held locks defer this thread's faults

    @contextlib.contextmanager
    def holding(self, lock: contextlib.AbstractContextManager[object]) -> Iterator[None]:
        """Take `lock` (a Lock or RLock; nesting and re-entry are fine); faults reported while
        this thread holds it, or any other lock taken this way, reach the listener when the
        outermost is released."""
        try:
            with lock:
                self._tls.depth = self._depth() + 1
                try:
                    yield
                finally:
                    self._tls.depth -= 1
        finally:
            if not self._depth():
                self.notify()

    @property
    def deferring(self) -> bool:
        """This thread holds a lock taken through `holding`: the listener would wait."""
        return bool(self._depth())

    def report(self, fault: F, pending: bool) -> None:
        """Record `fault` (stamped with the driver clock and the driver's name); `pending`:
        also raise it on the caller's next call. The listener runs now unless this thread is
        inside `holding`."""
        fault.time = self._clock.now()
        fault.device = self._device
        with self._lock:
            self._history.append(fault)
            self._unnotified.append(fault)
            if pending:
                self._pending.append(fault)
        self._log.warning("%s fault: %s", self._device, fault)
        if not self._depth():
            self.notify()

    def notify(self) -> None:
        """Hand every fault not yet notified to the listener, unless this thread is inside
        `holding` (then the outermost release does it). A listener that raises is logged."""
        if self._depth():
            return
        with self._lock:
            faults, self._unnotified = self._unnotified, []
        callback = self._callback()
        if callback is None:
            return
        for fault in faults:
            try:
                callback(fault)
            except Exception:
                self._log.exception("on_fault callback raised")

    def raise_pending(self) -> None:
        """Raise the oldest pending fault (and forget the others: the listener had them all)."""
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
    def history(self) -> list[F]:
        """Every fault reported so far, oldest first."""
        with self._lock:
            return list(self._history)

    def _depth(self) -> int:
        return getattr(self._tls, "depth", 0)
