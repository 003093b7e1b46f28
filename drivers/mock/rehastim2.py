"""A RehaStim2 emulator that speaks ScienceMode2, opened through pyserial as mock-rehastim2://NAME.

The emulator is the device as HASOMED's "ScienceMode2 - Description and Protocol" v1.24 describes
it (../shared/vendor/): Init every 500 ms until acknowledged by an InitAck that echoes its packet
number (4.1); answers with results, NACK (-1) on a bad CRC/length, -2 parameter error, -3 wrong
mode, UnknownCommand for commands it does not take; the 1200 ms watchdog (no valid packet: stop
stimulation, reset modes, send Init again; 2.3, 5.2).

Stimulation modes (3.6, Figure 4): start mode --InitChannelListMode--> initialised
--StartChannelListMode--> started (Start again = update); StopChannelListMode from any mode back
to *start mode*; SinglePulse only in start mode. Everything else is answered -3 (wrong mode):
Start in start mode, Init in initialised or started, SinglePulse outside start mode. A refused
GetStimulationModeAck carries only its result (4.2). Doublets/triplets need t1 >= nPgr * t2 and
channel execution 1 is "not yet implemented" (Table 2): both -2. Project choices: stimulation
commands before the Init handshake are refused (-3); pulse widths 1-19 us are refused (-2) like
everything `protocols.sciencemode2` refuses to encode (the firmware would raise them to 20).

Timing (1.3, 2.3; `drivers.mock.rehastim2_output`): a command is checked against the mode when
it arrives (so the mode a later command sees is the one the earlier ones left), its answer goes
out after a latency drawn per answer (default: the vendor's 10-24 ms, rarely up to 100 ms),
answers in order, and its effect on the output happens with the answer (the execution latency).
Parameters are used at the next t1 tick; updates replaced before a tick are recorded as
overwritten. `delivered_pulses` / `overwritten_updates` are the record; `output()` is what the
channels deliver now (the virtual arm reads it).

Time: all time-based behaviour runs in `poll(now)`, from the emulator's clock. Every host read and
write polls first, so with a `ManualClock` the emulator is deterministic (a zero-latency answer is
in the output buffer when the host's write returns; others appear when the clock reaches them).
With a real clock (`realtime=True`, the default for a non-manual clock) a thread polls at each
due answer and t1 tick (and every 10 ms), and host reads may block.

Fault injection: `inject_stimulation_error(code)`, `disconnect()`/`reconnect()` (the port raises
SerialException like a pulled USB adapter), `drop_answers(True)` (everything the device sends is
lost), `inject_busy(n)` (-8 busy), `inject_bytes(raw)` (line garbage).
`record` holds every frame received and sent.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import serial

from drivers.base import Clock, ManualClock, MonotonicClock
from drivers.mock.rehastim2_observe import (  # noqa: F401  (ChannelOutput re-exported)
    ChannelOutput,
    EmulatorObservation,
    RecordEntry,
)
from drivers.mock.rehastim2_output import (
    Latency,
    PulseGenerator,
)
from protocols import sciencemode2 as sm2

WATCHDOG_TIMEOUT_S = 1.2
INIT_PERIOD_S = 0.5
LINE_SETTINGS = {"baudrate": 460800, "bytesize": 8, "parity": "E", "stopbits": 1}


@dataclass
class _Job:
    """An answer due at `due`, and what executing its command does to the output."""

    due: float
    pkt: int
    answer: object
    effect: tuple | None = None  # ("start", channels, t1_s, pulses) | ("stop",)
    epoch: int = 0


class RehaStim2Emulator(EmulatorObservation):
    def __init__(
        self,
        name: str = "rehastim2",
        clock: Clock | None = None,
        *,
        protocol_version: int = 1,
        realtime: bool | None = None,
        latency: Latency | None = None,
    ) -> None:
        self.name = name
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.protocol_version = sm2.Init(protocol_version).version
        self.realtime = not isinstance(self.clock, ManualClock) if realtime is None else realtime
        self.latency = latency if latency is not None else Latency()
        self._rng = self.latency.sampler()
        self._cond = threading.Condition(threading.RLock())
        self._tx = bytearray()
        self._decoder = sm2.StreamDecoder(on_reject=self._on_reject)
        self._record: list[RecordEntry] = []
        self._now = self.clock.now()
        self.acknowledged = False
        self.mode = sm2.StimulationMode.START
        self.channels: tuple[int, ...] = ()
        self.main_time_code = 0
        self.group_time_code = sm2.GROUP_TIME_CODE_MIN
        self._jobs: deque[_Job] = deque()
        self._last_due = self._now
        self._epoch = 0  # bumped when the device resets: effects of older commands are void
        self._output = PulseGenerator()
        self._init_packets: set[int] = set()  # Init packet numbers not yet acknowledged
        self._last_valid: float | None = None
        self._next_init = self._now
        self._device_pkt = 0
        self._disconnected = False
        self._drop_answers = False
        self._busy = 0
        self.line_ok = True
        self.watchdog_expiries = 0
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None
        self.poll(self._now)  # powered on: the first Init goes out at once
        if self.realtime:
            self._thread = threading.Thread(
                target=self._run, name=f"rehastim2-emulator-{name}", daemon=True
            )
            self._thread.start()

    # ---- time ---------------------------------------------------------------------------
    def _run(self) -> None:
        with self._cond:
            while not self._stop_thread.is_set():
                self.poll()
                nxt = self._next_event()
                wait = 0.01 if nxt is None else min(0.01, max(nxt - self.clock.now(), 0.0))
                self._cond.wait(wait)

    def _next_event(self) -> float | None:
        times = []
        if self._jobs:
            times.append(self._jobs[0].due)
        if self._output.next_tick is not None:
            times.append(self._output.next_tick)
        if self.acknowledged and self._last_valid is not None:
            times.append(self._last_valid + WATCHDOG_TIMEOUT_S + 1e-9)
        return min(times) if times else None

    def poll(self, now: float | None = None) -> None:
        """Run the time-based behaviour up to `now`, in time order: due answers (and their
        effects), t1 ticks, the watchdog, the Init repeat."""
        with self._cond:
            now = self.clock.now() if now is None else now
            now = max(self._now, now)
            while True:
                nxt = self._next_event()
                if nxt is None or nxt > now:
                    break
                self._now = max(self._now, nxt)
                if self._jobs and self._jobs[0].due == nxt:
                    self._finish(self._jobs.popleft())
                elif self._output.next_tick == nxt:
                    self._output.tick()
                else:
                    self._expire()
            self._now = now
            if not self.acknowledged and self._now >= self._next_init:
                self._init_packets.add(self._send_unsolicited(sm2.Init(self.protocol_version)))
                self._next_init = self._now + INIT_PERIOD_S

    def _finish(self, job: _Job) -> None:
        """A command's execution completes: its answer goes out, its effect happens."""
        if job.effect is not None and job.epoch == self._epoch:
            if job.effect[0] == "start":
                _, channels, t1_s, pulses = job.effect
                self._output.apply(self._now, job.pkt, channels, t1_s, pulses)
            else:
                self._output.halt(self._now, "stop")
        self._emit(job.pkt, job.answer)

    def _expire(self) -> None:
        due = self._last_valid + WATCHDOG_TIMEOUT_S  # type: ignore[operator]
        self._event(f"watchdog expired (due at {due:.3f} s): stimulation stopped, modes reset")
        self.watchdog_expiries += 1
        self._reset_to_start("watchdog")
        self._jobs.clear()  # a reset device answers nothing it had not answered yet
        self.acknowledged = False
        self._init_packets.clear()
        self._next_init = self._now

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
                raise serial.SerialException(f"mock-rehastim2://{self.name}: no such device")
            self._event("port opened")

    def set_line_settings(self, **settings: object) -> None:
        with self._cond:
            wrong = {k: v for k, v in settings.items() if LINE_SETTINGS.get(k, v) != v}
            self.line_ok = not wrong
            if wrong:
                self._event(f"line settings differ from 460800 8E1: {wrong}")

    def _check_connected(self) -> None:
        if self._disconnected:
            raise serial.SerialException(
                f"mock-rehastim2://{self.name}: device disconnected (read/write failed)"
            )

    # ---- protocol -----------------------------------------------------------------------
    def _handle(self, frame: sm2.Frame) -> None:
        try:
            message: object | None = sm2.decode_message(frame)
            problem = ""
        except sm2.ProtocolError as exc:
            message, problem = None, str(exc)
        self._log("rx", frame.packet_number, frame.command, message, frame.encode(), problem)
        self._last_valid = self._now  # any frame with a good CRC feeds the watchdog
        cmd, pkt = frame.command, frame.packet_number
        if cmd == sm2.Command.INIT_ACK:
            self._on_init_ack(pkt, message)
        elif cmd == sm2.Command.WATCHDOG:
            pass
        elif cmd == sm2.Command.GET_STIMULATION_MODE:
            if message is None:
                self._answer(pkt, sm2.GetStimulationModeAck(sm2.Result.PARAMETER_ERROR, None))
            else:
                self._answer(pkt, sm2.GetStimulationModeAck(sm2.Result.OK, self.mode))
        elif cmd in (
            sm2.Command.INIT_CHANNEL_LIST_MODE,
            sm2.Command.START_CHANNEL_LIST_MODE,
            sm2.Command.STOP_CHANNEL_LIST_MODE,
            sm2.Command.SINGLE_PULSE,
        ):
            ack = sm2.MESSAGE_TYPES[sm2.ACK_FOR[cmd]]
            result, effect = self._execute(cmd, message)
            self._answer(pkt, ack(result), effect)
        else:  # unknown, MOTOmed range, or a device -> PC command sent by the host
            self._answer(pkt, sm2.UnknownCommand(cmd))

    def _on_init_ack(self, pkt: int, message: object | None) -> None:
        """4.1: InitAck echoes the packet number of the Init it answers; any other is ignored
        (the device keeps repeating Init)."""
        if not isinstance(message, sm2.InitAck) or not message.ok or self.acknowledged:
            return
        if pkt not in self._init_packets:
            self._event(f"InitAck packet {pkt} echoes no Init sent ({sorted(self._init_packets)})")
            return
        self.acknowledged = True
        self._init_packets.clear()
        self._event("handshake complete")

    def _execute(self, cmd: int, message: object | None) -> tuple[int, tuple | None]:
        """Check a stimulation command against Figure 4 on arrival; its result and its effect
        on the output (applied when the answer goes out)."""
        mode = sm2.StimulationMode
        if cmd == sm2.Command.STOP_CHANNEL_LIST_MODE:
            if message is None:
                return sm2.Result.PARAMETER_ERROR, None
            if self.mode == mode.STARTED:
                self._event("stimulation stopped by StopChannelListMode")
            self.mode, self.channels, self.main_time_code = mode.START, (), 0
            return sm2.Result.OK, ("stop",)
        if self._busy:
            self._busy -= 1
            return sm2.Result.BUSY, None
        if not self.acknowledged:
            return sm2.Result.WRONG_MODE, None
        if message is None:
            return sm2.Result.PARAMETER_ERROR, None
        if isinstance(message, sm2.InitChannelListMode):
            if self.mode != mode.START:
                return sm2.Result.WRONG_MODE, None
            self.channels, self.main_time_code = message.channels, message.main_time_code
            self.group_time_code = message.group_time_code
            self.mode = mode.INITIALISED
            return sm2.Result.OK, None
        if isinstance(message, sm2.StartChannelListMode):
            if self.mode == mode.START:
                return sm2.Result.WRONG_MODE, None
            if len(message.pulses) != len(self.channels):
                return sm2.Result.PARAMETER_ERROR, None
            try:
                sm2.check_group_timing(
                    self.main_time_code, self.group_time_code, [p.mode for p in message.pulses]
                )
            except sm2.ParameterError:
                return sm2.Result.PARAMETER_ERROR, None
            self.mode = mode.STARTED
            t1_s = sm2.main_time_ms(self.main_time_code) / 1000.0
            return sm2.Result.OK, ("start", self.channels, t1_s, message.pulses)
        if isinstance(message, sm2.SinglePulse):
            if self.mode != mode.START:
                return sm2.Result.WRONG_MODE, None
            self._event(f"single pulse on channel {message.channel}")
            return sm2.Result.OK, None
        raise AssertionError(f"unhandled stimulation command {cmd}")  # pragma: no cover

    def _on_reject(self, rejected: sm2.Rejected) -> None:
        complete = rejected.reason in ("bad_crc", "bad_length")
        pkt, cmd = rejected.packet_number, rejected.command
        self._log("rx", pkt if complete else None, cmd if complete else None, None,
                  rejected.raw, rejected.reason)  # fmt: skip
        if complete and cmd in sm2.ACK_FOR and pkt is not None:
            ack = sm2.MESSAGE_TYPES[sm2.ACK_FOR[cmd]](sm2.Result.TRANSFER_ERROR)
            self._answer(pkt, ack)

    def _reset_to_start(self, why: str) -> None:
        self._epoch += 1
        self._output.halt(self._now, why)
        self.channels, self.main_time_code = (), 0
        self.mode = sm2.StimulationMode.START

    def _answer(self, pkt: int, message: object, effect: tuple | None = None) -> None:
        """Queue an answer after this answer's latency, never before an earlier answer."""
        due = max(self._now + self.latency.draw(self._rng), self._last_due)
        self._last_due = due
        self._jobs.append(_Job(due, pkt, message, effect, self._epoch))
        if due <= self._now:
            self.poll(self._now)
        else:
            self._cond.notify_all()  # the real-time thread recomputes its next wake-up

    def _send_unsolicited(self, message: object) -> int:
        self._device_pkt = (self._device_pkt + 1) % 256
        self._emit(self._device_pkt, message)
        return self._device_pkt

    def _emit(self, pkt: int, message: object) -> None:
        raw = sm2.encode_message(pkt, message)  # type: ignore[arg-type]
        cmd = message.COMMAND  # type: ignore[attr-defined]
        if self._drop_answers:
            self._log("tx", pkt, cmd, message, raw, "dropped (drop_answers)")
            return
        self._tx += raw
        self._log("tx", pkt, cmd, message, raw)
        self._cond.notify_all()

    def _log(self, direction: str, pkt: int | None, cmd: int | None, message: object | None,
             raw: bytes, note: str = "") -> None:  # fmt: skip
        self._record.append(RecordEntry(self._now, direction, pkt, cmd, message, raw, note))

    def _event(self, note: str) -> None:
        self._log("event", None, None, None, b"", note)


_registry: dict[str, RehaStim2Emulator] = {}
_registry_lock = threading.Lock()


def create_emulator(name: str, clock: Clock | None = None, **kwargs: object) -> RehaStim2Emulator:
    """A new emulator reachable as mock-rehastim2://NAME; ValueError if NAME is taken."""
    if not name or "/" in name or "?" in name:
        raise ValueError(f"emulator name {name!r} must be non-empty without '/' or '?'")
    with _registry_lock:
        if name in _registry:
            raise ValueError(f"an emulator named {name!r} exists already")
        emulator = RehaStim2Emulator(name, clock, **kwargs)  # type: ignore[arg-type]
        _registry[name] = emulator
        return emulator


def get_emulator(name: str) -> RehaStim2Emulator:
    with _registry_lock:
        try:
            return _registry[name]
        except KeyError:
            raise LookupError(f"no emulator named {name!r} (have {sorted(_registry)})") from None


def get_or_create_emulator(name: str) -> RehaStim2Emulator:
    """The emulator NAME; created with a real-time clock if it does not exist yet."""
    with _registry_lock:
        if name not in _registry:
            _registry[name] = RehaStim2Emulator(name)
        return _registry[name]


def remove_emulator(name: str) -> None:
    with _registry_lock:
        emulator = _registry.pop(name, None)
    if emulator is not None:
        emulator.shutdown()


def emulator_names() -> list[str]:
    with _registry_lock:
        return sorted(_registry)
