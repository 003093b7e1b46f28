"""The ScienceMode2 serial link under the RehaStim2 driver: port, packet numbers, answer matching.

Synchronous read-on-demand: bytes are read only when someone needs them (`await_answer` for a
command, `pump` from the keep-alive step). Each decoded frame that answers a registered packet
number (with the expected ack command, or UnknownCommand) is filed for its waiter; every other
frame goes to `on_frame` (the driver: Init, StimulationError, keep-alive acks, strays).

Locks: read -> write -> state, never in another order. The write lock is held only for the
duration of one write (never while waiting for an answer), so a stop frame goes out at once
from any thread. A port error makes the link dead for good (`StimulatorLinkLost`).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

import serial

from drivers.base import Clock
from drivers.rehastim2_faults import (
    FaultReporter,
    StimulatorLinkLost,
    StimulatorNack,
    StimulatorProtocolError,
    StimulatorTimeout,
    StimulatorUsageError,
)
from protocols import sciencemode2 as sm2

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
PORT_ERRORS = (serial.SerialException, OSError)

FrameHandler = Callable[[sm2.Frame, object], None]


class Link:
    def __init__(self, url: str, clock: Clock, reporter: FaultReporter) -> None:
        self.url = url
        self.clock = clock
        self.reporter = reporter
        self.on_frame: FrameHandler | None = None
        self.port: serial.SerialBase | None = None
        self.decoder = sm2.StreamDecoder()
        self.dead: StimulatorLinkLost | None = None
        self.closed = False
        self.last_tx = 0.0
        self._read_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._state = threading.Lock()
        self._pkt = -1
        self._waiting: dict[int, int] = {}  # packet number -> ack command expected
        self._answers: dict[int, tuple[int, object]] = {}

    def open(self) -> None:
        if self.url.lower().startswith("mock-rehastim2://"):
            import drivers.mock  # noqa: F401  (registers the URL scheme with pyserial)
        try:
            self.port = serial.serial_for_url(
                self.url, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S, **SERIAL_SETTINGS
            )
        except (*PORT_ERRORS, ValueError) as exc:
            fault = StimulatorLinkLost(f"cannot open {self.url}: {exc}")
            self.reporter.report(fault, pending=False)
            raise fault from exc

    def close(self) -> None:
        self.closed = True
        port, self.port = self.port, None
        if port is not None:
            with contextlib.suppress(PORT_ERRORS):
                port.close()

    def raise_if_dead(self) -> None:
        if self.dead is not None:
            raise self.dead.with_traceback(None)

    def send(
        self, message: Any, expect: int | None, unless: Callable[[], bool] | None = None
    ) -> int | None:
        """Write one frame now; register `expect` (an ack command) for its packet number.
        `unless()` true under the write lock: nothing is written, None returned."""
        port = self.port
        if port is None:
            raise StimulatorUsageError("not connected")
        with self.reporter.holding(self._write_lock):
            if unless is not None and unless():
                return None
            with self._state:
                self._pkt = (self._pkt + 1) % 256
                pkt = self._pkt
                if expect is not None:
                    self._waiting[pkt] = expect
                    self._answers.pop(pkt, None)
            try:
                port.write(sm2.encode_message(pkt, message))
            except PORT_ERRORS as exc:
                self._lost(exc)
            self.last_tx = self.clock.now()
        return pkt

    def await_answer(self, pkt: int, command: int, timeout: float) -> object:
        """The ack of `command` sent as `pkt`, within `timeout` s of real time (bytes on a wire
        take real time whatever the session clock says); typed faults otherwise."""
        expect = sm2.ACK_FOR[command]
        deadline = time.monotonic() + timeout
        while True:
            with self._state:
                answer = self._answers.pop(pkt, None)
                if answer is not None:
                    self._waiting.pop(pkt, None)
            if answer is not None:
                break
            self.raise_if_dead()
            if time.monotonic() >= deadline:
                with self._state:
                    self._waiting.pop(pkt, None)
                self._fail(StimulatorTimeout(command, pkt, timeout))
            if not self.pump(block=True):
                time.sleep(0.0005)  # a port that does not block (mock): do not spin hot
        answer_command, message = answer
        if answer_command != expect:
            self._fail(StimulatorProtocolError(f"packet {pkt}: expected ack {expect}: {message}"))
        result = getattr(message, "result", 0)
        if result != sm2.Result.OK:
            self._fail(StimulatorNack(command, pkt, result))
        return message

    def take_answer(self, pkt: int) -> object | None:
        """The answer to `pkt` if it has arrived (no waiting); the registration ends with it."""
        with self._state:
            answer = self._answers.pop(pkt, None)
            if answer is not None:
                self._waiting.pop(pkt, None)
        return None if answer is None else answer[1]

    def forget(self, pkt: int) -> None:
        """Stop expecting an answer to `pkt` (a late one then goes to on_frame)."""
        with self._state:
            self._waiting.pop(pkt, None)
            self._answers.pop(pkt, None)

    def pump(self, block: bool) -> bool:
        """Read what is there (block: wait up to one read timeout for a byte), dispatch it."""
        port = self.port
        if port is None or self.dead is not None:
            return False
        with self.reporter.holding(self._read_lock):
            try:
                n = port.in_waiting
                data = port.read(n) if n else (port.read(1) if block else b"")
                if data and block and not n and port.in_waiting:
                    data += port.read(port.in_waiting)
            except PORT_ERRORS as exc:
                if self.closed:
                    return False
                self._lost(exc)
            for frame in self.decoder.feed(data):
                self._dispatch(frame)
        return bool(data)

    def _dispatch(self, frame: sm2.Frame) -> None:
        try:
            message: object = sm2.decode_message(frame)
        except sm2.ProtocolError as exc:
            fault = StimulatorProtocolError(f"bad frame from device: {exc}")
            self.reporter.report(fault, pending=True)
            return
        with self._state:
            expected = self._waiting.get(frame.packet_number)
            if frame.command in (expected, sm2.Command.UNKNOWN_COMMAND) and expected is not None:
                self._answers[frame.packet_number] = (frame.command, message)
                return
        if self.on_frame is not None:
            self.on_frame(frame, message)

    def _fail(self, fault: Any) -> None:
        self.reporter.report(fault, pending=False)
        raise fault

    def _lost(self, exc: BaseException) -> None:
        with self._state:
            first = self.dead is None
            if first:
                self.dead = StimulatorLinkLost(f"serial link to {self.url} lost: {exc}")
            dead = self.dead
        if first:
            self.reporter.report(dead, pending=False)  # type: ignore[arg-type]
        raise dead from exc  # type: ignore[misc]
