"""HASOMED RehaStim2 driver (ScienceMode2 over serial), behind `drivers.base.Stimulator`.

Design (synchronous read-on-demand, no reader thread):
- Input is read only when someone needs it: a command waiting for its answer, or `service()`
  (the keep-alive step) draining what arrived. Every frame goes through one dispatcher, which
  files answers by packet number for the waiter that registered it, answers the device's Init,
  and turns StimulationError / an unexpected Init / unknown or malformed answers into faults.
  With the emulator under a `ManualClock`, answers are in the buffer as soon as the write
  returns, so everything is deterministic and nothing sleeps.
- Keep-alive: `service(now)` sends GetStimulationMode when nothing was sent for
  `keepalive_interval` (0.25 s, half the required 0.5 s and a fifth of the device's 1.2 s
  watchdog) and checks that its ack arrives within `answer_timeout` and reports the mode the
  driver expects. Real rigs let a background thread call it every 20 ms (`background=True`, the
  default unless the clock is a ManualClock); a simulated session calls `service(now)` itself
  every control period.
- Answer timeouts of commands are real time (they wait for bytes on a wire); keep-alive timing
  is on the driver's clock.
- Faults: every fault is passed to `on_fault` (from whichever thread found it). A fault found
  inside a caller's own command is raised there; one found elsewhere (keep-alive, an
  unsolicited frame) is raised by the caller's next configure/update/service call. A lost port
  is persistent: every later call raises StimulatorLinkLost.
- `stop()` and `emergency_stop()` may be called from any thread at any time: the stop frame is
  written at once under a write lock that is only ever held for the duration of one write
  (never while waiting for an answer), and `stop()` then waits for the ack.
- Locks: read -> write -> state (never acquired in another order).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import serial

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
from protocols import sciencemode2 as sm2

log = logging.getLogger(__name__)

SERIAL_SETTINGS: dict[str, Any] = {
    "baudrate": 460800,
    "bytesize": serial.EIGHTBITS,
    "parity": serial.PARITY_EVEN,
    "stopbits": serial.STOPBITS_ONE,
    "xonxoff": False,
    "rtscts": False,
    "dsrdtr": False,
}
READ_TIMEOUT_S = 0.005  # one blocking read while waiting for an answer
WRITE_TIMEOUT_S = 0.1
SERVICE_PERIOD_S = 0.02  # background keep-alive thread
_PORT_ERRORS = (serial.SerialException, OSError)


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
        self._port: serial.SerialBase | None = None
        self._decoder = sm2.StreamDecoder()
        self._read_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._state = threading.RLock()
        self._pkt = -1
        self._waiting: dict[int, int] = {}  # packet number -> ack command expected
        self._answers: dict[int, tuple[int, object]] = {}
        self._keepalive: tuple[int, float, int] | None = None  # pkt, sent at, epoch
        self._epoch = 0  # bumped by every state-changing command
        self._expected_mode: int | None = None
        self._last_tx = 0.0
        self._connected_at: float | None = None
        self._handshaking = False
        self._reporter = FaultReporter(self.clock, lambda: self.on_fault)
        self._dead: StimulatorLinkLost | None = None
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
        if self._port is not None:
            raise StimulatorUsageError("already connected")
        if self.url.lower().startswith("mock-rehastim2://"):
            import drivers.mock  # noqa: F401  (registers the URL scheme with pyserial)
        try:
            self._port = serial.serial_for_url(
                self.url, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S, **SERIAL_SETTINGS
            )
        except (*_PORT_ERRORS, ValueError) as exc:
            fault = StimulatorLinkLost(f"cannot open {self.url}: {exc}")
            self._report(fault, pending=False)
            raise fault from exc
        try:
            self._handshake(timeout)
        except BaseException:
            port, self._port = self._port, None
            port.close()
            raise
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
                self._raise_if_dead()
                self._reporter.raise_pending()
                if time.monotonic() >= deadline:
                    self._fail(StimulatorTimeout(sm2.Command.INIT, -1, timeout))
                self._pump(block=True)
            while self._pump(block=False):  # answer Init frames already queued, quietly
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
        self._transact(sm2.StartChannelListMode(pulses))
        with self._state:
            self._expected_mode = sm2.StimulationMode.STARTED
        self._reporter.raise_pending()

    def emergency_stop(self) -> int:
        """Write StopChannelListMode now without waiting for its ack; the packet number.
        A negative ack arriving later is reported as a fault."""
        self._raise_if_dead()
        if self._port is None or self._closed:
            return -1
        with self._state:
            self._epoch += 1
            self._expected_mode = None
        return self._send(sm2.StopChannelListMode(), expect=None)

    def stop(self) -> None:
        """Write StopChannelListMode at once, then wait for its ack. Any thread, any time;
        a no-op before connect and after close. Raises on NACK, timeout or a lost port."""
        if self._port is None or self._closed:
            return
        self._raise_if_dead()
        with self._state:
            self._epoch += 1
            self._expected_mode = None
        pkt = self._send(sm2.StopChannelListMode(), expect=sm2.Command.STOP_CHANNEL_LIST_MODE_ACK)
        self._await(pkt, sm2.Command.STOP_CHANNEL_LIST_MODE, self.answer_timeout)
        with self._state:
            self._expected_mode = (
                sm2.StimulationMode.INITIALISED if self.channels else sm2.StimulationMode.START
            )

    def service(self, now: float | None = None) -> None:
        """Keep-alive step: drain input, check the last keep-alive's answer, send a new one
        when due. Raises a pending fault. Call every control period when background=False."""
        if self._port is None:
            raise StimulatorUsageError("service() before connect()")
        self._raise_if_dead()
        self._service(self.clock.now() if now is None else now)
        self._reporter.raise_pending()

    def close(self) -> None:
        """Stop stimulation if the link allows, end the keep-alive thread, close the port."""
        if self._closed:
            return
        self._thread_stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        if self._port is not None and self._dead is None:
            try:
                self.stop()
            except RehaStim2Fault as exc:  # already reported through on_fault
                log.warning("stop during close failed: %s", exc)
        self._closed = True
        if self._port is not None:
            with contextlib.suppress(_PORT_ERRORS):
                self._port.close()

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
        return self._port is not None and not self._closed and self._dead is None

    @property
    def dropped_frames(self) -> dict[str, int]:
        return dict(self._decoder.dropped)

    # ---- transactions -----------------------------------------------------------------------
    def _transact(self, message: Any) -> object:
        self._check_usable()
        self._reporter.raise_pending()
        with self._state:
            self._epoch += 1
            self._expected_mode = None
        pkt = self._send(message, expect=sm2.ACK_FOR[message.COMMAND])
        return self._await(pkt, message.COMMAND, self.answer_timeout)

    def _send(self, message: Any, expect: int | None) -> int:
        port = self._port
        if port is None:
            raise StimulatorUsageError("not connected")
        with self._reporter.holding(self._write_lock):
            with self._state:
                self._pkt = (self._pkt + 1) % 256
                pkt = self._pkt
                if expect is not None:
                    self._waiting[pkt] = expect
                    self._answers.pop(pkt, None)
            raw = sm2.encode_message(pkt, message)
            try:
                port.write(raw)
            except _PORT_ERRORS as exc:
                self._link_lost(exc)
            with self._state:
                self._last_tx = self.clock.now()
        return pkt

    def _await(self, pkt: int, command: int, timeout: float) -> object:
        expect = sm2.ACK_FOR[command]
        deadline = time.monotonic() + timeout
        while True:
            with self._state:
                answer = self._answers.pop(pkt, None)
                if answer is not None or self._dead is not None:
                    self._waiting.pop(pkt, None)
            if answer is not None:
                break
            self._raise_if_dead()
            if time.monotonic() >= deadline:
                with self._state:
                    self._waiting.pop(pkt, None)
                self._fail(StimulatorTimeout(command, pkt, timeout))
            if not self._pump(block=True):
                time.sleep(0.0005)  # a port that does not block (mock): do not spin hot
        answer_command, message = answer
        if answer_command != expect:
            self._fail(
                StimulatorProtocolError(f"packet {pkt}: expected ack {expect}, got {message}")
            )
        result = getattr(message, "result", 0)
        if result != sm2.Result.OK:
            self._fail(StimulatorNack(command, pkt, result))
        return message

    # ---- input ------------------------------------------------------------------------------
    def _pump(self, block: bool) -> bool:
        """Read what is there (block: wait up to one read timeout for a byte) and dispatch it."""
        port = self._port
        if port is None or self._dead is not None:
            return False
        with self._reporter.holding(self._read_lock):
            try:
                n = port.in_waiting
                data = port.read(n) if n else (port.read(1) if block else b"")
                if data and block and not n and port.in_waiting:
                    data += port.read(port.in_waiting)
            except _PORT_ERRORS as exc:
                if self._closed:
                    return False
                self._link_lost(exc)
            for frame in self._decoder.feed(data):
                self._dispatch(frame)
        return bool(data)

    def _dispatch(self, frame: sm2.Frame) -> None:
        try:
            message = sm2.decode_message(frame)
        except sm2.ProtocolError as exc:
            self._report(StimulatorProtocolError(f"bad frame from device: {exc}"), pending=True)
            return
        cmd, pkt = frame.command, frame.packet_number
        if isinstance(message, sm2.Init):
            self._on_init(message)
        elif isinstance(message, sm2.StimulationError):
            with self._state:
                self._epoch += 1
                self._expected_mode = sm2.StimulationMode.START
            self._report(StimulationErrorFault(message.code), pending=True)
        else:
            with self._state:
                ka = self._keepalive
                if pkt in self._waiting and cmd in (
                    self._waiting[pkt],
                    sm2.Command.UNKNOWN_COMMAND,
                ):
                    self._answers[pkt] = (cmd, message)
                    return
                if ka is not None and ka[0] == pkt and cmd == sm2.Command.GET_STIMULATION_MODE_ACK:
                    self._keepalive = None
                    self._check_keepalive_answer(message, ka[2])  # type: ignore[arg-type]
                    return
                self.unexpected_answers += 1
            result = getattr(message, "result", 0)
            if isinstance(message, sm2.UnknownCommand) or result != sm2.Result.OK:
                self._report(
                    StimulatorProtocolError(f"unexpected answer {message} (packet {pkt})")
                    if result == 0
                    else StimulatorNack(sm2.COMMAND_FOR_ACK.get(cmd, cmd), pkt, result),
                    pending=True,
                )

    def _check_keepalive_answer(self, ack: sm2.GetStimulationModeAck, epoch: int) -> None:
        if not ack.ok:
            self._report(StimulatorNack(sm2.Command.GET_STIMULATION_MODE, -1, ack.result), True)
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
        self._send(sm2.InitAck(result), expect=None)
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
        if self._dead is not None or self._closed or self._handshaking:
            return
        self._pump(block=False)
        with self._state:
            ka = self._keepalive
            if ka is not None and now - ka[1] > self.answer_timeout:
                self._keepalive = None
            else:
                ka = None
            due = now - self._last_tx >= self.keepalive_interval
        if ka is not None:
            fault = StimulatorTimeout(sm2.Command.GET_STIMULATION_MODE, ka[0], self.answer_timeout)
            self._report(fault, pending=True)
        if due:
            pkt = self._send(sm2.GetStimulationMode(), expect=None)
            with self._state:
                self._keepalive = (pkt, now, self._epoch)

    def _run(self) -> None:
        while not self._thread_stop.wait(SERVICE_PERIOD_S):
            try:
                self._service(self.clock.now())
            except RehaStim2Fault:
                pass  # reported through on_fault and raised on the caller's next call
            except Exception as exc:  # never lose an error in this thread
                fault = StimulatorProtocolError(f"keep-alive thread failed: {exc!r}")
                self._report(fault, pending=True)
            if self._dead is not None:
                return

    # ---- faults -------------------------------------------------------------------------------
    def _report(self, fault: RehaStim2Fault, pending: bool) -> None:
        self._reporter.report(fault, pending)

    def _fail(self, fault: RehaStim2Fault) -> None:
        self._report(fault, pending=False)
        raise fault

    def _link_lost(self, exc: BaseException) -> None:
        with self._state:
            first = self._dead is None
            if first:
                self._dead = StimulatorLinkLost(f"serial link to {self.url} lost: {exc}")
            dead = self._dead
        if first:
            self._report(dead, pending=False)  # type: ignore[arg-type]
        raise dead from exc  # type: ignore[misc]

    def _raise_if_dead(self) -> None:
        if self._dead is not None:
            raise self._dead.with_traceback(None)

    def _check_usable(self) -> None:
        if self._closed:
            raise StimulatorUsageError("this RehaStim2 is closed")
        self._raise_if_dead()
        if self._port is None:
            raise StimulatorUsageError("not connected: call connect() first")
