"""What the RehaStim2 and P24 drivers share around their protocols: the clock and background
choice, the fault reporter and the send lock taken through it, the keep-alive thread, the
`service`/`update_unless`/`close` skeletons and the state queries.

Each driver keeps its own device: its link, messages, pacing and answer checks. A driver calls
`_init_serial` first in its constructor and provides `_service(now)` (one keep-alive step) and
`_stop_for_close()` (what it sends to stop when the program closes it).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Self

from drivers.base import (
    ChannelStimulation,
    Clock,
    FaultCallback,
    ManualClock,
    MonotonicClock,
    Stimulator,
)
from drivers.errors import StimulatorFault, StimulatorProtocolError, StimulatorUsageError
from drivers.fault_reporter import FaultReporter


class SerialStimulator(Stimulator):
    DEVICE: ClassVar[str]  # "RehaStim2": log lines and messages
    SERVICE_PERIOD_S: ClassVar[float]  # the background keep-alive thread's period
    _link: Any

    def _init_serial(self, url: str, clock: Clock | None, on_fault: FaultCallback | None,
                     background: bool | None, logger: logging.Logger) -> None:  # fmt: skip
        self.url, self.on_fault, self._log = url, on_fault, logger
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        # real rigs: a keep-alive thread; simulated time: the session calls service()
        self.background = (
            not isinstance(self.clock, ManualClock) if background is None else background
        )
        self._reporter: FaultReporter[Any] = FaultReporter(
            self.clock, lambda: self.on_fault, device=self.DEVICE, logger=logger
        )
        # "stopped?" + the write, atomically: an emergency stop is never followed by an update
        self._send_lock = threading.RLock()
        self._connected = self._closed = False
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()

    def _service(self, now: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _stop_for_close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---- public API shared by both ----------------------------------------------------------
    def update_unless(
        self, stimulation: Sequence[ChannelStimulation], stopped: Callable[[], bool]
    ) -> bool:
        """`update` unless `stopped()`, checked under the send lock, the lock under which
        `emergency_stop` writes its frame: no update can follow a stop written after a stop
        request (issue 12.1). False if refused (nothing sent)."""
        with self._sending():
            if stopped():
                return False
            self.update(stimulation)
        return True

    def service(self, now: float | None = None) -> None:
        """One keep-alive step (read answers, check timeouts, send what is due); raises a
        pending fault. Call every control period when background=False (simulated time)."""
        if not self._connected:
            raise StimulatorUsageError("service() before connect()")
        self._link.raise_if_dead()
        self._service(self.clock.now() if now is None else now)
        self._reporter.raise_pending()

    def close(self) -> None:
        """Stop stimulation if the link allows, end the keep-alive thread, close the port."""
        if self._closed:
            return
        self._thread_stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        if self._connected and self._link.dead is None:
            try:
                self._stop_for_close()
            except StimulatorFault as exc:  # already reported through on_fault
                self._log.warning("stop during close failed: %s", exc)
        self._closed = True
        self._link.close()

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def faults(self) -> list[Any]:
        """Every fault reported so far, oldest first."""
        return self._reporter.history

    def line_fd(self) -> int | None:
        """The OS descriptor of the open serial port; None before connect, after close, or
        for a URL port without one. For a second stop path in another process (a duplicate
        passed over a Unix socket): this driver stays the port's only writer."""
        port = self._link.port
        if port is None or self._closed:
            return None
        try:
            fd = port.fileno()
        except Exception:  # a URL port (loop://, mock-...://) has none
            return None
        return fd if isinstance(fd, int) and fd >= 0 else None

    @property
    def is_connected(self) -> bool:
        return self._connected and not self._closed and self._link.dead is None

    @property
    def dropped_frames(self) -> dict[str, int]:
        return dict(self._link.decoder.dropped)

    # ---- shared internals -------------------------------------------------------------------
    def _sending(self) -> contextlib.AbstractContextManager[None]:
        """The send lock, taken so that on_fault runs only once it is released."""
        return self._reporter.holding(self._send_lock)

    def _check_usable(self) -> None:
        if self._closed:
            raise StimulatorUsageError(f"this {self.DEVICE} is closed")
        self._link.raise_if_dead()
        if not self._connected:
            raise StimulatorUsageError("not connected: call connect() first")

    def _start_keepalive(self, name: str) -> None:
        if self.background:
            self._thread = threading.Thread(target=self._run, name=name, daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._thread_stop.wait(self.SERVICE_PERIOD_S):
            try:
                self._service(self.clock.now())
            except StimulatorFault:
                pass  # reported through on_fault and raised on the caller's next call
            except Exception as exc:  # never lose an error in this thread
                fault = StimulatorProtocolError(f"keep-alive thread failed: {exc!r}")
                self._reporter.report(fault, pending=True)
            if self._link.dead is not None:
                return
