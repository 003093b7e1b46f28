"""HASOMED RehaStim2 driver (ScienceMode2 over serial), behind `drivers.base.Stimulator`.

Design (details of the link layer in `drivers.rehastim2_link`):
- Synchronous read-on-demand, no reader thread: input is read when a command waits for its
  answer or when `service()` drains it. Answers are matched by packet number and ack command;
  the driver handles everything else (the device's Init, StimulationError, keep-alive acks).
  With the emulator under a `ManualClock` answers are in the buffer as soon as the write
  returns, so everything is deterministic and nothing sleeps.
- Keep-alive: `service(now)` sends GetStimulationMode when nothing was sent for
  `keepalive_interval` (0.25 s: half the required 0.5 s, a fifth of the device's 1.2 s
  watchdog) and checks that its ack arrives within `answer_timeout` and reports the mode the
  driver expects. Real rigs let a background thread call it every 20 ms (`background=True`, the
  default unless the clock is a ManualClock); a simulated session calls `service(now)` itself
  every control period. Command answer timeouts are real time; keep-alive timing uses the clock.
- Faults: every fault goes to `on_fault` (run outside the driver's I/O locks, so it may call
  stop()). A fault found inside a caller's own command is raised there; one found elsewhere
  (keep-alive, an unsolicited frame) is raised by the caller's next configure/update/service.
  A lost port is persistent: every later call raises StimulatorLinkLost.
- `stop()` / `emergency_stop()`: any thread, any time; the stop frame is written at once.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from drivers.base import (
    ChannelStimulation,
    Clock,
    FaultCallback,
    ManualClock,
    MonotonicClock,
    Stimulator,
)
from drivers.rehastim2_faults import (
    FaultReporter,
    RehaStim2Fault,
    StimulationErrorFault,
    StimulatorLinkLost,
    StimulatorNack,
    StimulatorProtocolError,
    StimulatorReset,
    StimulatorTimeout,
    StimulatorUsageError,
)
from drivers.rehastim2_link import SERIAL_SETTINGS, Link
from protocols import sciencemode2 as sm2

log = logging.getLogger(__name__)

SERVICE_PERIOD_S = 0.02  # background keep-alive thread
__all__ = [  # the faults are re-exported so callers need one import
    "SERIAL_SETTINGS",
    "RehaStim2",
    "RehaStim2Fault",
    "StimulationErrorFault",
    "StimulatorLinkLost",
    "StimulatorNack",
    "StimulatorProtocolError",
    "StimulatorReset",
    "StimulatorTimeout",
    "StimulatorUsageError",
]

_REFUSED = object()  # _transact: `unless` was true, nothing written


class RehaStim2(Stimulator):
    def __init__(
        self,
        url: str,
        clock: Clock | None = None,
        *,
        on_fault: FaultCallback | None = None,
        answer_timeout: float = 0.15,
        keepalive_interval: float = 0.25,
        background: bool | None = None,
        supported_versions: Sequence[int] = (1,),
    ) -> None:
        if not 0 < keepalive_interval <= 0.5:
            raise ValueError(f"keepalive_interval must be in (0, 0.5] s, got {keepalive_interval}")
        if not 0 < answer_timeout <= 1.0:
            raise ValueError(f"answer_timeout must be in (0, 1] s, got {answer_timeout}")
        self.url = url
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.on_fault = on_fault
        self.answer_timeout = answer_timeout
        self.keepalive_interval = keepalive_interval
        self.background = (
            not isinstance(self.clock, ManualClock) if background is None else background
        )
        self.supported_versions = tuple(supported_versions)
        self._state = threading.RLock()
        self._service_lock = threading.RLock()  # one keep-alive step at a time
        self._keepalive: tuple[int, float, int] | None = None  # pkt, sent at, epoch
        self._epoch = 0  # bumped by every state-changing command
        self._expected_mode: int | None = None
        self._connected_at: float | None = None
        self._handshaking = False
        self._reporter = FaultReporter(self.clock, lambda: self.on_fault)
        self._link = Link(url, self.clock, self._reporter)
        self._link.on_frame = self._on_frame
        self._connected = False
        self._closed = False
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()
        self.channels: tuple[int, ...] = ()
        self.main_time_code = 0
        self.device_version: int | None = None
        self.unexpected_answers = 0

    # ---- public API -----------------------------------------------------------------------
    def connect(self, timeout: float = 2.0) -> None:
        """Open the port and answer the device's Init (it repeats every 0.5 s; a device still
        acknowledged by a previous connection sends it after its 1.2 s watchdog)."""
        if self._closed:
            raise StimulatorUsageError("this RehaStim2 was closed; make a new one")
        if self._link.port is not None:
            raise StimulatorUsageError("already connected")
        self._link.open()
        try:
            self._handshake(timeout)
        except BaseException:
            self._link.close()
            self._link.closed = False  # a failed connect may be retried
            raise
        self._connected = True
        self._connected_at = self.clock.now()
        self._expected_mode = sm2.StimulationMode.START
        if self.background:
            self._thread = threading.Thread(
                target=self._run, name="rehastim2-keepalive", daemon=True
            )
            self._thread.start()

    def _handshake(self, timeout: float) -> None:
        self._handshaking = True
        deadline = time.monotonic() + timeout
        try:
            while self.device_version is None:
                self._link.raise_if_dead()
                self._reporter.raise_pending()
                if time.monotonic() >= deadline:
                    fault = StimulatorTimeout(sm2.Command.INIT, -1, timeout)
                    self._report(fault, pending=False)
                    raise fault
                self._link.pump(block=True)
            while self._link.pump(block=False):  # answer Init frames already queued, quietly
                pass
        finally:
            self._handshaking = False
        self._reporter.raise_pending()

    def configure(
        self,
        channels: Sequence[int],
        frequency_hz: float,
        *,
        low_frequency_factor: int = 0,
        low_frequency_channels: Sequence[int] = (),
    ) -> None:
        """InitChannelListMode for `channels` (1-8) at `frequency_hz` (1-50 Hz, rounded to the
        0.5 ms main-time grid; the delivered value is `frequency_hz` afterwards)."""
        message = sm2.InitChannelListMode(
            tuple(channels),
            sm2.main_time_code_for_frequency(frequency_hz),
            low_frequency_factor,
            tuple(low_frequency_channels),
        )
        self._transact(message)
        with self._state:
            self.channels, self.main_time_code = message.channels, message.main_time_code
            self._expected_mode = sm2.StimulationMode.INITIALISED
        self._reporter.raise_pending()

    def update(self, stimulation: Sequence[ChannelStimulation]) -> None:
        """StartChannelListMode: start or change stimulation. Give exactly the configured
        channels (any order); every value is validated before anything is sent."""
        self._update(stimulation, None)

    def _update(
        self, stimulation: Sequence[ChannelStimulation], unless: Callable[[], bool] | None
    ) -> bool:
        entries = list(stimulation)
        for entry in entries:
            if not isinstance(entry, ChannelStimulation):
                raise sm2.ParameterError("stimulation", entry, "ChannelStimulation entries")
        given = sm2.check_channels([e.channel for e in entries], "stimulation channels")
        if self.channels and given != self.channels:
            raise sm2.ParameterError(
                "stimulation channels", given, f"exactly the configured channels {self.channels}"
            )
        ordered = sorted(entries, key=lambda e: e.channel)
        pulses = tuple(sm2.ChannelPulse(e.pulse_width_us, e.current_mA, e.mode) for e in ordered)
        if self._transact(sm2.StartChannelListMode(pulses), unless=unless) is _REFUSED:
            return False
        with self._state:
            self._expected_mode = sm2.StimulationMode.STARTED
        self._reporter.raise_pending()
        return True

    def update_unless(
        self, stimulation: Sequence[ChannelStimulation], stopped: Callable[[], bool]
    ) -> bool:
        """`update` with `stopped()` checked under the link's write lock, the lock that also
        writes `emergency_stop`'s frame: no update can follow a stop written after a stop
        request. False if refused (nothing written)."""
        return self._update(stimulation, stopped)

    def emergency_stop(self) -> int:
        """Write StopChannelListMode now without waiting for its ack; the packet number.
        A negative ack arriving later is reported as a fault."""
        self._link.raise_if_dead()
        if not self._connected or self._closed:
            return -1
        with self._state:
            self._epoch += 1
            self._expected_mode = None
        return self._link.send(sm2.StopChannelListMode(), expect=None)

    def stop(self) -> None:
        """Write StopChannelListMode at once, then wait for its ack. Any thread, any time;
        a no-op before connect and after close. Raises on NACK, timeout or a lost port."""
        if not self._connected or self._closed:
            return
        self._link.raise_if_dead()
        with self._state:
            self._epoch += 1
            self._expected_mode = None
        stop = sm2.Command.STOP_CHANNEL_LIST_MODE
        pkt = self._link.send(sm2.StopChannelListMode(), expect=sm2.ACK_FOR[stop])
        self._link.await_answer(pkt, stop, self.answer_timeout)
        with self._state:
            self._expected_mode = (
                sm2.StimulationMode.INITIALISED if self.channels else sm2.StimulationMode.START
            )

    def service(self, now: float | None = None) -> None:
        """Keep-alive step: drain input, check the last keep-alive's answer, send a new one
        when due. Raises a pending fault. Call every control period when background=False."""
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
                self.stop()
            except RehaStim2Fault as exc:  # already reported through on_fault
                log.warning("stop during close failed: %s", exc)
        self._closed = True
        self._link.close()

    def __enter__(self) -> RehaStim2:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def frequency_hz(self) -> float | None:
        return (
            sm2.frequency_for_main_time_code(self.main_time_code) if self.main_time_code else None
        )

    @property
    def faults(self) -> list[RehaStim2Fault]:
        """Every fault reported so far, oldest first."""
        return self._reporter.history

    @property
    def expected_mode(self) -> int | None:
        """The stimulation mode the device should be in (0 start, 1 initialised, 2 started);
        None while a command's answer is outstanding or after an emergency stop."""
        return self._expected_mode

    @property
    def is_connected(self) -> bool:
        return self._connected and not self._closed and self._link.dead is None

    @property
    def dropped_frames(self) -> dict[str, int]:
        return dict(self._link.decoder.dropped)

    # ---- transactions and incoming frames -------------------------------------------------
    def _transact(self, message: Any, unless: Callable[[], bool] | None = None) -> object:
        if self._closed:
            raise StimulatorUsageError("this RehaStim2 is closed")
        self._link.raise_if_dead()
        if not self._connected:
            raise StimulatorUsageError("not connected: call connect() first")
        self._reporter.raise_pending()
        with self._state:
            self._epoch += 1
            self._expected_mode = None
        pkt = self._link.send(message, expect=sm2.ACK_FOR[message.COMMAND], unless=unless)
        if pkt is None:
            return _REFUSED
        return self._link.await_answer(pkt, message.COMMAND, self.answer_timeout)

    def _on_frame(self, frame: sm2.Frame, message: object) -> None:
        """Every frame that is not the answer a command waits for (called under the read lock)."""
        cmd, pkt = frame.command, frame.packet_number
        if isinstance(message, sm2.Init):
            self._on_init(message)
            return
        if isinstance(message, sm2.StimulationError):
            with self._state:
                self._epoch += 1
                self._expected_mode = sm2.StimulationMode.START
            self._report(StimulationErrorFault(message.code), pending=True)
            return
        with self._state:
            self.unexpected_answers += 1
        result = getattr(message, "result", 0)
        if result != sm2.Result.OK:
            self._report(StimulatorNack(sm2.COMMAND_FOR_ACK.get(cmd, cmd), pkt, result), True)
        elif isinstance(message, sm2.UnknownCommand):
            self._report(StimulatorProtocolError(f"unexpected {message} (packet {pkt})"), True)

    def _check_keepalive_answer(self, ack: object, pkt: int, epoch: int) -> None:
        if not isinstance(ack, sm2.GetStimulationModeAck):
            self._report(StimulatorProtocolError(f"keep-alive (packet {pkt}) got {ack}"), True)
        elif not ack.ok:
            self._report(StimulatorNack(sm2.Command.GET_STIMULATION_MODE, pkt, ack.result), True)
        elif epoch == self._epoch and self._expected_mode not in (None, ack.mode):
            self._report(
                StimulatorProtocolError(
                    f"device reports stimulation mode {ack.mode}, expected {self._expected_mode}"
                ),
                pending=True,
            )

    def _on_init(self, init: sm2.Init) -> None:
        ok = init.version in self.supported_versions
        result = sm2.Result.OK if ok else sm2.Result.INCOMPATIBLE_VERSION
        self._link.send(sm2.InitAck(result), expect=None)
        if not ok:
            self._report(
                StimulatorProtocolError(
                    f"device protocol version {init.version} not in {self.supported_versions}"
                ),
                pending=True,
            )
            return
        with self._state:
            self.device_version = init.version
            fresh = self._handshaking or (
                self._connected_at is not None
                and self._epoch == 0
                and self.clock.now() - self._connected_at < 0.6
            )
            if fresh:  # a repeat of the handshake Init, before any command
                return
            self._epoch += 1
            self._expected_mode = sm2.StimulationMode.START
            self.channels, self.main_time_code = (), 0
        self._report(
            StimulatorReset(
                "device sent Init again (watchdog expired or restart): stimulation has stopped"
            ),
            pending=True,
        )

    # ---- keep-alive ---------------------------------------------------------------------------
    def _service(self, now: float) -> None:
        with self._service_lock:
            self._keepalive_step(now)

    def _keepalive_step(self, now: float) -> None:
        if self._link.dead is not None or self._closed or self._handshaking:
            return
        self._link.pump(block=False)
        with self._state:
            ka, epoch = self._keepalive, self._epoch
        if ka is not None:  # the previous keep-alive: answered, still in time, or timed out
            pkt, sent_at, sent_epoch = ka
            answer = self._link.take_answer(pkt)
            if answer is not None or now - sent_at > self.answer_timeout:
                self._keepalive = None
                if answer is not None:
                    self._check_keepalive_answer(answer, pkt, sent_epoch)
                else:
                    self._link.forget(pkt)
                    timeout = StimulatorTimeout(
                        sm2.Command.GET_STIMULATION_MODE, pkt, self.answer_timeout
                    )
                    self._report(timeout, pending=True)
        if now - self._link.last_tx >= self.keepalive_interval:
            # registered before the write, so whoever reads the answer files it for us
            pkt = self._link.send(
                sm2.GetStimulationMode(), expect=sm2.Command.GET_STIMULATION_MODE_ACK
            )
            if self._keepalive is None:
                self._keepalive = (pkt, now, epoch)
            else:
                self._link.forget(pkt)  # still waiting for the previous one: watchdog feed only

    def _run(self) -> None:
        while not self._thread_stop.wait(SERVICE_PERIOD_S):
            try:
                self._service(self.clock.now())
            except RehaStim2Fault:
                pass  # reported through on_fault and raised on the caller's next call
            except Exception as exc:  # never lose an error in this thread
                fault = StimulatorProtocolError(f"keep-alive thread failed: {exc!r}")
                self._report(fault, pending=True)
            if self._link.dead is not None:
                return

    # ---- faults -------------------------------------------------------------------------------
    def _report(self, fault: RehaStim2Fault, pending: bool) -> None:
        self._reporter.report(fault, pending)
