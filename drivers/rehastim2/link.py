"""The ScienceMode2 serial link under the RehaStim2 driver: port, packet numbers, answer matching.

Read-on-demand: bytes are read only when someone needs them (`pump`, from the driver's calls and
its keep-alive step). Commands are pipelined: `send` registers the packet number with the ack it
expects (an `InFlight`) *before* writing, and each decoded frame that answers a registered packet
(with the expected ack command, or UnknownCommand) goes to `on_answer` with its registration;
every other frame goes to `on_frame` (Init, StimulationError, strays); an answer damaged on the
line (its packet number and command still readable) to `on_damaged`. `overdue` hands back the
registrations older than the answer timeout (vendor 2.3: MaxResponseTime 100 ms).

Locks: read -> write -> state, never in another order; callbacks run outside the state lock. The
write lock is held only for one write, so a stop frame goes out at once from any thread. A port
error makes the link dead for good (`StimulatorLinkLost`). A port this process already holds is
refused with a clear fault (opening a tty twice fails deep in termios otherwise).
"""

from __future__ import annotations

import contextlib
import os
import termios
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial

from drivers.base import Clock
from drivers.errors import (
    CommandWording,
    StimulationErrorFault,
    StimulatorLinkLost,
    StimulatorProtocolError,
    StimulatorUsageError,
)
from drivers.fault_reporter import FaultReporter
from drivers.serial_write import write_frame
from protocols import sciencemode2 as sm2
from protocols import sciencemode_framing as framing

SERIAL_SETTINGS: dict[str, Any] = {
    "baudrate": 460800,
    "bytesize": serial.EIGHTBITS,
    "parity": serial.PARITY_EVEN,
    "stopbits": serial.STOPBITS_ONE,
    "xonxoff": False,
    "rtscts": False,
    "dsrdtr": False,
}


# How ScienceMode2 names its commands and results in a refusal or a timeout.
WORDING = CommandWording(sm2.Command, sm2.result_meaning)


def stimulation_error_fault(code: int) -> StimulationErrorFault:
    """The device reported a StimulationError; it has stopped and is back in start mode."""
    return StimulationErrorFault(
        code, f"device stimulation error {code}: {sm2.error_meaning(code)}"
    )


READ_TIMEOUT_S = 0.005  # one blocking read while waiting for an answer
WRITE_TIMEOUT_S = 0.1
PORT_ERRORS = (serial.SerialException, OSError, termios.error)

FrameHandler = Callable[[sm2.Frame, object], None]


@dataclass(frozen=True)
class InFlight:
    """A command on the wire waiting for its answer."""

    pkt: int
    command: int
    expect: int  # the ack command
    sent_at: float  # driver clock
    info: object = None  # what the driver needs when the answer comes (e.g. the pulses)


AnswerHandler = Callable[[InFlight, object], None]

_held_ports: set[str] = set()  # ports this process has open (a tty opened twice breaks)
_held_lock = threading.Lock()


def _port_key(url: str) -> str:
    return url if "://" in url else os.path.realpath(url)


class Link:
    def __init__(self, url: str, clock: Clock, reporter: FaultReporter) -> None:
        self.url = url
        self.clock = clock
        self.reporter = reporter
        self.on_frame: FrameHandler | None = None
        self.on_answer: AnswerHandler | None = None
        self.port: serial.SerialBase | None = None
        self.on_damaged: Callable[[InFlight], bool] | None = None
        self.decoder = sm2.StreamDecoder(on_reject=self._on_reject)
        self.dead: StimulatorLinkLost | None = None
        self.closed = False
        self.last_tx = 0.0
        self._read_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._state = threading.Lock()
        self._pkt = -1
        self._waiting: dict[int, InFlight] = {}  # packet number -> its registration
        self._key: str | None = None

    def open(self) -> None:
        if self.url.lower().startswith("mock-rehastim2://"):
            import drivers.mock  # noqa: F401  (registers the URL scheme with pyserial)
        key = _port_key(self.url)
        with _held_lock:
            if key in _held_ports:
                fault = StimulatorLinkLost(
                    f"cannot open {self.url}: this program already has it open "
                    "(close the other connection first)"
                )
                self.reporter.report(fault, pending=False)
                raise fault
            _held_ports.add(key)
        try:
            self.port = serial.serial_for_url(
                self.url, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S, **SERIAL_SETTINGS
            )
        except (*PORT_ERRORS, ValueError) as exc:
            with _held_lock:
                _held_ports.discard(key)
            fault = StimulatorLinkLost(f"cannot open {self.url}: {exc}")
            self.reporter.report(fault, pending=False)
            raise fault from exc
        self._key = key

    def close(self) -> None:
        self.closed = True
        port, self.port = self.port, None
        if port is not None:
            with contextlib.suppress(PORT_ERRORS):
                port.close()
        with _held_lock:
            if self._key is not None:
                _held_ports.discard(self._key)
            self._key = None

    def raise_if_dead(self) -> None:
        if self.dead is not None:
            raise self.dead.with_traceback(None)

    def send(
        self, message: Any, expect: int | None, *, info: object = None, echo: int | None = None
    ) -> int:
        """Write one frame now with the next packet number (or `echo`, for an InitAck: 4.1);
        register `expect` (an ack command) for it before the write. Returns the packet number."""
        port = self.port
        if port is None:
            raise StimulatorUsageError("not connected")
        with self.reporter.holding(self._write_lock):
            with self._state:
                if echo is None:
                    self._pkt = (self._pkt + 1) % 256
                pkt = self._pkt if echo is None else echo
                if expect is not None:
                    self._waiting[pkt] = InFlight(
                        pkt, int(message.COMMAND), expect, self.clock.now(), info
                    )
            try:
                write_frame(port, sm2.encode_message(pkt, message))
            except PORT_ERRORS as exc:
                self._lost(exc)
            self.last_tx = self.clock.now()
        return pkt

    @property
    def next_packet(self) -> int:
        """The packet number the next `send` uses (sends are serialised by the driver)."""
        with self._state:
            return (self._pkt + 1) % 256

    @property
    def in_flight(self) -> list[InFlight]:
        with self._state:
            return list(self._waiting.values())

    def overdue(self, now: float, timeout: float) -> list[InFlight]:
        """Registrations older than `timeout`, removed (a late answer then goes to on_frame)."""
        with self._state:
            late = [f for f in self._waiting.values() if now - f.sent_at > timeout]
            for f in late:
                del self._waiting[f.pkt]
        return late

    def forget_all(self) -> list[InFlight]:
        """The device reset: nothing in flight will be answered."""
        with self._state:
            gone, self._waiting = list(self._waiting.values()), {}
        return gone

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
            flight = self._waiting.get(frame.packet_number)
            if flight is not None and frame.command in (
                flight.expect,
                sm2.Command.UNKNOWN_COMMAND,
            ):
                del self._waiting[frame.packet_number]
            else:
                flight = None
        if flight is not None and self.on_answer is not None:
            self.on_answer(flight, message)
        elif self.on_frame is not None:
            self.on_frame(frame, message)

    def _on_reject(self, rejected: framing.Rejected) -> None:
        """A frame damaged on the line (bad CRC or length) whose unverified packet number and
        command are those of the answer a command in flight waits for: `on_damaged` decides
        (True: handled, the registration is dropped; False: it stays and may time out)."""
        pkt, handler = rejected.packet_number, self.on_damaged
        if rejected.reason not in ("bad_crc", "bad_length") or pkt is None or handler is None:
            return
        with self._state:
            flight = self._waiting.get(pkt)
            if flight is None or rejected.command != flight.expect:
                return
            del self._waiting[pkt]
        if not handler(flight):
            with self._state:
                self._waiting.setdefault(pkt, flight)

    def _lost(self, exc: BaseException) -> None:
        with self._state:
            first = self.dead is None
            if first:
                self.dead = StimulatorLinkLost(f"serial link to {self.url} lost: {exc}")
            dead = self.dead
        if first:
            self.reporter.report(dead, pending=False)  # type: ignore[arg-type]
        raise dead from exc  # type: ignore[misc]
