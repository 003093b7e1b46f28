"""The ScienceMode4 serial link under the P24 driver: port, packet numbers, answer matching.

Synchronous read-on-demand, as the RehaStim2's link: bytes are read only when a caller waits
for an answer (`wait`) or the keep-alive step drains them (`pump`). A packet is sent either
"sync" (its caller waits for the answer) or "async" (the answer goes to `on_answer` when it
arrives; `expire` lists those never answered). Unsolicited packets (General_Error) and late
answers go to `on_other`. The write lock is held for one write only, so Ml_Stop goes out at
once from any thread; fault callbacks never run while this thread holds the read or write
lock (`drivers.fault_reporter.FaultReporter.holding`). A port error makes the link dead for good
(StimulatorLinkLost).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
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
from protocols import sciencemode4 as sm4

# hardware.md, "Later: RehaMove3 / P24": 3,000,000 baud, 8N2, RTS/CTS.
SERIAL_SETTINGS: dict[str, Any] = {
    "baudrate": 3_000_000,
    "bytesize": serial.EIGHTBITS,
    "parity": serial.PARITY_NONE,
    "stopbits": serial.STOPBITS_TWO,
    "rtscts": True,
    "xonxoff": False,
}


# How ScienceMode4 names its commands and results in a refusal or a timeout.
WORDING = CommandWording(sm4.Command, sm4.result_meaning)


def stimulation_error_fault(channel: int, state: int) -> StimulationErrorFault:
    """A channel reported an error state (electrode error, low current, timeout); with
    stop_all_channels_on_error the device has stopped every channel. Channel 0: a refused
    command, no channel."""
    where = f"channel {channel}: " if channel else ""
    return StimulationErrorFault(
        state, f"{where}{sm4.state_meaning(state)}; stimulation stopped", channel=channel
    )


READ_TIMEOUT_S = 0.005
PORT_ERRORS = (serial.SerialException, OSError)

AnswerHandler = Callable[[int, int, object], None]  # packet, request command, answer


class Link:
    def __init__(self, url: str, clock: Clock, reporter: FaultReporter) -> None:
        self.url, self.clock, self.reporter = url, clock, reporter
        self.on_answer: AnswerHandler | None = None
        self.on_other: Callable[[object], None] | None = None
        self.decoder = sm4.StreamDecoder()
        self.port: serial.SerialBase | None = None
        self.dead: StimulatorLinkLost | None = None
        self.closed = False
        self._read_lock, self._write_lock = threading.Lock(), threading.Lock()
        self._state = threading.Lock()
        self._pkt = -1
        self._sync: dict[int, int] = {}  # packet -> ack command, a caller waits for it
        self._answers: dict[int, tuple[int, object]] = {}
        self._async: dict[int, tuple[int, float]] = {}  # packet -> (ack command, sent at)

    def open(self) -> None:
        if self.url.lower().startswith("mock-p24://"):
            import drivers.mock  # noqa: F401  (registers the URL scheme with pyserial)
        try:
            self.port = serial.serial_for_url(
                self.url, timeout=READ_TIMEOUT_S, write_timeout=0.1, **SERIAL_SETTINGS
            )
        except (*PORT_ERRORS, ValueError) as exc:
            fault = StimulatorLinkLost(f"cannot open {self.url}: {exc}")
            self.reporter.report(fault, pending=False)
            raise fault from exc

    def close(self) -> None:
        self.closed = True
        port, self.port = self.port, None
        if port is not None:
            with contextlib.suppress(*PORT_ERRORS):
                port.close()

    def raise_if_dead(self) -> None:
        if self.dead is not None:
            raise self.dead.with_traceback(None)

    def send(self, message: Any, sync: bool) -> int:
        """Write one packet now; the packet number its answer will carry."""
        port = self.port
        if port is None:
            raise StimulatorUsageError("not connected")
        ack = sm4.ACK_FOR[message.COMMAND]
        with self.reporter.holding(self._write_lock):  # on_fault runs after the release
            with self._state:
                self._pkt = (self._pkt + 1) % sm4.PACKET_MODULO
                pkt = self._pkt
                self._answers.pop(pkt, None)
                self._async.pop(pkt, None)
                self._sync.pop(pkt, None)
                if sync:
                    self._sync[pkt] = ack
                else:
                    self._async[pkt] = (ack, self.clock.now())
            try:
                write_frame(port, sm4.encode_message(pkt, message))
            except PORT_ERRORS as exc:
                self._lost(exc)
        return pkt

    def wait(self, pkt: int, command: int, timeout: float) -> tuple[int, object]:
        """(answer command, answer) to the sync packet `pkt` within `timeout` s of real time
        (bytes on a wire take real time whatever the session clock says)."""
        deadline = time.monotonic() + timeout
        while True:
            with self._state:
                answer = self._answers.pop(pkt, None)
            if answer is not None:
                return answer
            self.raise_if_dead()
            if time.monotonic() >= deadline:
                with self._state:
                    self._sync.pop(pkt, None)
                fault = WORDING.timeout(command, pkt, timeout)
                self.reporter.report(fault, pending=False)
                raise fault
            if not self.pump(block=True):
                time.sleep(0.0005)  # a port that does not block (mock): do not spin hot

    def expire(self, now: float, timeout: float) -> list[tuple[int, int]]:
        """(packet, ack command) of the async packets unanswered for longer than `timeout`."""
        with self._state:
            late = [(p, c) for p, (c, at) in self._async.items() if now - at > timeout]
            for p, _ in late:
                self._async.pop(p)
        return late

    def pump(self, block: bool) -> bool:
        """Read what is there (block: up to one read timeout for a byte), dispatch it."""
        port = self.port
        if port is None or self.dead is not None:
            return False
        with self.reporter.holding(self._read_lock):  # on_fault runs after the release
            try:
                n = port.in_waiting
                data = port.read(n) if n else (port.read(1) if block else b"")
                if data and block and not n and port.in_waiting:
                    data += port.read(port.in_waiting)
                for frame in self.decoder.feed(data):
                    self._dispatch(frame)
            except PORT_ERRORS as exc:
                if not self.closed:
                    with contextlib.suppress(StimulatorLinkLost):
                        self._lost(exc)
                data = b""
        return bool(data)

    def _dispatch(self, frame: sm4.Frame) -> None:
        try:
            message: Any = sm4.decode_message(frame)
        except sm4.ProtocolError as exc:
            self.reporter.report(StimulatorProtocolError(f"bad packet from device: {exc}"), True)
            return
        pkt, cmd = frame.packet_number, frame.command
        with self._state:
            expected = self._sync.get(pkt)
            if expected is not None and cmd in (expected, sm4.Command.UNKNOWN_CMD):
                self._sync.pop(pkt)
                self._answers[pkt] = (cmd, message)
                return
            pending = self._async.get(pkt)
            if pending is not None and cmd in (pending[0], sm4.Command.UNKNOWN_CMD):
                self._async.pop(pkt)
            else:
                pending = None
        if pending is not None and self.on_answer is not None:
            self.on_answer(pkt, pending[0] - 1, message)
        elif pending is None and self.on_other is not None:
            self.on_other(message)

    def _lost(self, exc: BaseException) -> None:
        with self._state:
            first = self.dead is None
            if first:
                self.dead = StimulatorLinkLost(f"serial link to {self.url} lost: {exc}")
            dead = self.dead
        if first:
            self.reporter.report(dead, pending=False)
        raise dead from exc
