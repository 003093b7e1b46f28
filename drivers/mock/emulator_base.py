"""What the stimulator emulators (RehaStim2, P24) share: the host side of the wire, the record,
the answer latency and its queue, the pulse record, and the registry that URLs open by name.

Each emulator keeps its own device: its protocol, state machine and timing rules (the vendor's
documents differ per device); only the plumbing around a device that sits behind a serial port
lives here. An emulator subclasses `SerialEmulator`, calls `_init_wire` first in its constructor,
and implements `poll(now)` (the time-based behaviour) and `_handle(frame)` (one decoded frame).
"""

from __future__ import annotations

import bisect
import random
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar

import serial

from drivers.base import Clock, ManualClock, MonotonicClock

RECORD_LIMIT = 200_000  # delivered pulses kept, the newest (about 2 h of one channel at 25 Hz)
LOST_NOTE = "lost on the line (injected)"  # a host frame the device never saw: not received
T = TypeVar("T")
E = TypeVar("E", bound="SerialEmulator")


@dataclass(frozen=True)
class RecordEntry:
    """One line of an emulator's record. direction: "rx" = host -> device, "tx" = device ->
    host, "event" = a state change or injected fault (then only `note` is meaningful)."""

    time: float
    direction: str
    packet_number: int | None
    command: int | None
    message: object | None
    raw: bytes
    note: str = ""


@dataclass(frozen=True)
class ChannelOutput:
    """What one channel is delivering right now (the virtual arm reads this)."""

    channel: int
    active: bool
    pulse_width_us: int
    current_mA: float
    mode: int = 0


@dataclass(frozen=True)
class DeliveredPulse:
    """One pulse (or pulse group) the device really generated on one channel at `time`;
    `packet_number`: the update whose parameters it used, where the emulator tracks it."""

    time: float
    channel: int
    pulse_width_us: int
    current_mA: float
    mode: int = 0
    packet_number: int | None = None


@dataclass(frozen=True)
class Latency:
    """Answer latency [s] drawn per answer: uniform in [typical_min_s, typical_max_s], and with
    probability `tail_probability` uniform in [typical_max_s, max_s]. The defaults are the
    RehaStim2 vendor's figures (ScienceMode2 2.3). `Latency.none()` answers at once."""

    typical_min_s: float = 0.010
    typical_max_s: float = 0.024
    tail_probability: float = 0.01
    max_s: float = 0.100
    seed: int | None = 0

    def __post_init__(self) -> None:
        if not 0 <= self.typical_min_s <= self.typical_max_s <= self.max_s:
            raise ValueError(f"need 0 <= typical min <= typical max <= max, got {self}")
        if not 0 <= self.tail_probability <= 1:
            raise ValueError(f"tail_probability must be in [0, 1], got {self.tail_probability}")

    @classmethod
    def none(cls) -> Latency:
        return cls(0.0, 0.0, 0.0, 0.0)

    @classmethod
    def fixed(cls, seconds: float) -> Latency:
        return cls(seconds, seconds, 0.0, seconds)

    def sampler(self) -> random.Random:
        return random.Random(self.seed)

    def draw(self, rng: random.Random) -> float:
        if self.tail_probability and rng.random() < self.tail_probability:
            return rng.uniform(self.typical_max_s, self.max_s)
        return rng.uniform(self.typical_min_s, self.typical_max_s)


class AnswerQueue(Generic[T]):
    """Answers waiting for their time. `in_order`: an answer never leaves before one queued
    earlier (its due time is raised to the previous one's); otherwise each keeps its own."""

    def __init__(self, in_order: bool, start: float = 0.0) -> None:
        self.in_order = in_order
        self._items: deque[tuple[float, T]] = deque()
        self._last_due = start

    def push(self, due: float, item: T) -> float:
        """Queue `item` for `due`; the time it will really leave."""
        if self.in_order:
            due = max(due, self._last_due)
            self._last_due = due
        self._items.append((due, item))
        return due

    @property
    def next_due(self) -> float | None:
        if not self._items:
            return None
        return self._items[0][0] if self.in_order else min(d for d, _ in self._items)

    def pop_next(self) -> T:
        """The first queued answer (in order: the next to leave)."""
        return self._items.popleft()[1]

    def pop_ready(self, now: float) -> list[T]:
        """Every answer due by `now`, in the order they were queued."""
        ready = [item for due, item in self._items if due <= now]
        if ready:
            self._items = deque((d, i) for d, i in self._items if d > now)
        return ready

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


class PulseRecord:
    """The pulses an emulator really delivered (the newest `limit`) and the updates it
    overwrote before any pulse used them."""

    def __init__(self, limit: int = RECORD_LIMIT) -> None:
        self.delivered: deque[DeliveredPulse] = deque(maxlen=limit)
        self.overwritten: list[Any] = []


class SerialEmulator:
    """The host side of an emulated serial device: the byte buffers the pyserial port and the
    pty bridge use, line settings, an unplugged cable, dropped answers, line garbage, and the
    record of everything received, sent and done."""

    SCHEME: ClassVar[str]  # "mock-rehastim2"
    LINE_SETTINGS: ClassVar[dict[str, object]]
    LINE_TEXT: ClassVar[str]  # the line settings for a therapist: "460800 8E1"
    DROP_REASONS: ClassVar[Sequence[str]]  # the decoder's reasons for dropping bytes
    DISCONNECTED: ClassVar[str] = "device disconnected"
    DEFAULT_LATENCY: ClassVar[Latency]  # of a new emulator (and of a URL's query)
    latency: Latency

    def _init_wire(self, name: str, clock: Clock | None, realtime: bool | None,
                   decoder: Any) -> None:  # fmt: skip
        self.name = name
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.realtime = not isinstance(self.clock, ManualClock) if realtime is None else realtime
        self._cond = threading.Condition(threading.RLock())
        self._tx = bytearray()
        self._decoder = decoder
        self._record: list[RecordEntry] = []
        self._now = self.clock.now()
        self._disconnected = False
        self._drop_answers = False
        self.line_ok = True
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None

    def _start_thread(self, target: Callable[[], None], name: str) -> None:
        """The real-time poll thread (only with `realtime`)."""
        if self.realtime:
            self._thread = threading.Thread(target=target, name=name, daemon=True)
            self._thread.start()

    def poll(self, now: float | None = None) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _handle(self, frame: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def set_latency(self, latency: Latency) -> None:
        """Answers from now on take `latency` (draws restart from its seed)."""
        with self._cond:
            self.latency = latency
            self._rng = latency.sampler()
            self._event(f"answer latency set to {latency}")

    def shutdown(self) -> None:
        """Stop the real-time poll thread (if any)."""
        self._stop_thread.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        with self._cond:
            self._cond.notify_all()

    # ---- the host side of the wire (used by the pyserial port and the pty bridge) -------
    def host_write(self, data: bytes) -> None:
        with self._cond:
            self.poll()
            self._check_connected()
            if not self.line_ok:
                self._event(f"{len(data)} bytes garbled by wrong line settings")
                return
            for frame in self._decoder.feed(bytes(data)):
                self._handle(frame)

    def host_read(self, size: int, timeout: float | None = 0.0) -> bytes:
        """Up to `size` bytes; in real-time mode waits up to `timeout` s (None = until data)."""
        with self._cond:
            self.poll()
            self._check_connected()
            if self.realtime and timeout != 0 and len(self._tx) < size:
                stopped = self._stop_thread.is_set
                self._cond.wait_for(
                    lambda: len(self._tx) >= size or self._disconnected or stopped(), timeout
                )
                self._check_connected()
            if not self.line_ok:
                self._tx.clear()
            out = bytes(self._tx[:size])
            del self._tx[:size]
            return out

    def host_in_waiting(self) -> int:
        with self._cond:
            self.poll()
            self._check_connected()
            return len(self._tx) if self.line_ok else 0

    def host_reset_input(self) -> None:
        with self._cond:
            self._tx.clear()

    def host_open(self) -> None:
        with self._cond:
            if self._disconnected:
                raise serial.SerialException(f"{self.SCHEME}://{self.name}: no such device")
            self._event("port opened")

    def set_line_settings(self, **settings: object) -> None:
        with self._cond:
            wrong = {k: v for k, v in settings.items() if self.LINE_SETTINGS.get(k, v) != v}
            self.line_ok = not wrong
            if wrong:
                self._event(f"line settings differ from {self.LINE_TEXT}: {wrong}")

    def _check_connected(self) -> None:
        if self._disconnected:
            raise serial.SerialException(f"{self.SCHEME}://{self.name}: {self.DISCONNECTED}")

    # ---- faults of the wire ---------------------------------------------------------------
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

    def inject_bytes(self, raw: bytes) -> None:
        """Put raw bytes (garbage, partial frames) on the line towards the host."""
        with self._cond:
            self._tx += raw
            self._log("tx", None, None, None, bytes(raw), "injected bytes")
            self._cond.notify_all()

    # ---- the record -------------------------------------------------------------------------
    def _log(self, direction: str, pkt: int | None, cmd: int | None, message: object | None,
             raw: bytes, note: str = "") -> None:  # fmt: skip
        self._record.append(RecordEntry(self._now, direction, pkt, cmd, message, raw, note))

    def _event(self, note: str) -> None:
        self._log("event", None, None, None, b"", note)

    @property
    def record(self) -> list[RecordEntry]:
        with self._cond:
            return list(self._record)

    def received(
        self, command: int | None = None, since: float = float("-inf")
    ) -> list[RecordEntry]:
        """Frames received with a good CRC (optionally only those of one command), at or after
        `since`. The record is in time order (the emulator's time never goes back), so only
        its tail from `since` is copied: a query for the last trial stays short in a long
        session, and only that part crosses a process boundary."""
        with self._cond:
            start = bisect.bisect_left(self._record, since, key=lambda e: e.time)
            tail = self._record[start:]
        return [
            e
            for e in tail
            if e.direction == "rx" and e.note not in self.DROP_REASONS and e.note != LOST_NOTE
            if command is None or e.command == command
        ]

    def sent(self, command: int | None = None) -> list[RecordEntry]:
        """Frames sent and not dropped (optionally only those of one command)."""
        return [
            e
            for e in self.record
            if e.direction == "tx" and e.command is not None and not e.note
            if command is None or e.command == command
        ]

    def events(self) -> list[str]:
        return [e.note for e in self.record if e.direction == "event"]


class Registry(Generic[E]):
    """Emulators by name, so that a URL (mock-rehastim2://NAME) finds the one a test or the
    mock rig created, or creates a real-time one."""

    def __init__(self, factory: type[E], what: str) -> None:
        self.factory, self._what = factory, what
        self._items: dict[str, E] = {}
        self._lock = threading.Lock()

    def create(self, name: str, clock: Clock | None = None, **kwargs: object) -> E:
        """A new emulator NAME; ValueError if NAME is taken or not a plain name."""
        if not name or "/" in name or "?" in name:
            raise ValueError(f"emulator name {name!r} must be non-empty without '/' or '?'")
        with self._lock:
            if name in self._items:
                raise ValueError(f"{self._what} named {name!r} exists already")
            emulator = self.factory(name, clock, **kwargs)
            self._items[name] = emulator
            return emulator

    def get(self, name: str) -> E:
        with self._lock:
            try:
                return self._items[name]
            except KeyError:
                raise LookupError(
                    f"no emulator named {name!r} (have {sorted(self._items)})"
                ) from None

    def get_or_create(self, name: str, **kwargs: object) -> tuple[E, bool]:
        """The emulator NAME and whether it was created now (on the real clock, `kwargs`)."""
        with self._lock:
            if name in self._items:
                return self._items[name], False
            self._items[name] = self.factory(name, **kwargs)
            return self._items[name], True

    def remove(self, name: str) -> None:
        with self._lock:
            emulator = self._items.pop(name, None)
        if emulator is not None:
            emulator.shutdown()

    def names(self) -> list[str]:
        with self._lock:
            return sorted(self._items)
