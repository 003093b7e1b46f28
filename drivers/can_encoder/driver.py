"""Elbow-angle sensor: a CiA 406 CANopen absolute encoder, through python-can and `canopen`.

CiA 301 (NMT, SDO, PDO configuration) is done by `canopen`; the encoder profile pieces (EDS,
TPDO1 layout and decoding, angle conversion) come from protocols.cia406.

`start` runs the SDO start sequence of drivers.can_encoder.setup (profile and mapping checks,
period by SDO to 0x6200 or 0x1800 sub 5, NMT start) and returns once the node is operational.

Two receive modes (`threaded`):
- threaded=True (real rigs): canopen's Network runs python-can's Notifier thread; samples arrive
  on it. A supervisor thread re-configures a restarted node (SDO cannot run on the receive thread,
  which must deliver the answers) and watches for the receive thread dying (lost link).
- threaded=False (the real-time loop's rigs, simulated sessions, tests): nothing runs in the
  background. `poll()` drains the frames already received in the calling thread (on an slcan
  port only the bytes already in the tty, `nothing_arrived`: a read of an empty tty waits for
  the kernel's tty worker), so with a ManualClock a run is a deterministic function of the
  calls made. With a Notifier, a frame sent by an emulator would be applied at a
  moment decided by the thread scheduler, so the sample seen by the next control step would vary
  from run to run. SDO exchanges (start, recovery) still need someone to deliver the answers
  while canopen's SDO client blocks; for their duration a short-lived Notifier is run.

Samples carry the frame's receive time on the driver's Clock: with `bus_timestamps` (default on
a real clock) python-can's wall-clock `Message.timestamp` carried over, so a frame that waited
for the next poll keeps its true age; otherwise the time of processing. Frame handling and the
filter in front of canopen: drivers.can_encoder.reception (malformed frames are counted, never a
sample). Faults are SensorFault subclasses, passed to `on_fault` and raised once, oldest first,
on the caller's next start/latest/poll/is_stale/check; a lost link on every call. A node that
restarts (boot-up) or leaves OPERATIONAL (heartbeat; one of HEARTBEAT_MS is set on a node that
has none) while running is re-configured and re-started, then reported as `EncoderRestarted`
(recovered or not): samples were missed and the session must decide. An EMCY with a non-zero
code is an `EncoderEmergency`; so is an error register (0x1001, read at every start) that no EMCY
announced: a STOPPED node sends none. In polled mode `latest()` polls first, so a runner that
only knows AngleSensor works unchanged.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import threading
import time
from pathlib import Path

import can
import canopen
from canopen.emcy import EmcyError

from drivers.base import AngleSample, AngleSensor, Clock, FaultCallback, MonotonicClock
from drivers.can_encoder.reception import (
    SDO_FRAME_LENGTH,
    EncoderStats,
    FrameListener,
    install_cia301_listener,
    is_cia301_frame,
)
from drivers.can_encoder.setup import (
    SLCAN_DEFAULTS,
    SLCAN_POLLED_READ_TIMEOUT_S,
    TIMER_CHOICES,
    TimerChoice,
    configure_node,
    sdo_pump,
)
from drivers.errors import (
    CanLinkError,
    EncoderEmergency,
    EncoderInternalError,
    EncoderRestarted,
    SensorFault,
)
from protocols import cia406

log = logging.getLogger(__name__)

_NOTIFIER_CYCLE = 0.1


def nothing_arrived(bus: can.BusABC) -> bool:
    """Whether an slcan adapter's serial port (python-can's `serialPortOrig`) has no byte in
    its input queue and python-can holds no line read earlier: then the polled drain ends
    without a read. Any other bus: False (its recv(0) is asked).

    A non-blocking select or read of an EMPTY tty is not free on Linux: n_tty_poll and
    n_tty_read first wait for the tty's flip-buffer work (flush_work: bytes the device sent on
    their way into the line discipline), which runs in a kworker of normal priority. Under
    real-time load that worker waits for a CPU, and a real-time loop reading the encoder waited
    with it: measured in 3-joint real-clock trials beside another real-time session, one
    encoder's read blocked 20-100 ms (the loop thread neither running nor runnable, its kernel
    stack in __flush_work < n_tty_poll < do_select), 9-14 missed samples a trial. python-can's
    slcan recv ends every drain with such a read (one byte, select first). TIOCINQ
    (`in_waiting`) counts what the line discipline holds without waiting for the worker;
    bytes still in the flip buffer are read at the next poll."""
    port = getattr(bus, "serialPortOrig", None)
    if port is None:
        return False
    queued = getattr(bus, "_queue", None)  # lines python-can read while awaiting an answer
    if queued is not None and queued.qsize():
        return False
    return not port.in_waiting


class CanEncoder(AngleSensor):
    """A CiA 406 encoder node as an AngleSensor. See the module doc for modes and faults.

    bus: an open python-can bus to use (not shut down by close), else one is opened from
      interface/channel/bitrate. eds: the object dictionary (default: the shipped EDS).
    zero_offset_rad: calibrated offset subtracted from the encoder angle (see protocols.cia406).
    expected_units_per_rev: if given, the node's 0x6001 must equal it.
    bus_options: more keyword arguments for python-can's bus (e.g. tty_baudrate for slcan);
      interface "slcan" gets SLCAN_DEFAULTS unless given, and in polled mode reads that never
      wait (SLCAN_POLLED_READ_TIMEOUT_S), except during SDO exchanges.
    """

    def __init__(
        self,
        node_id: int = 1,
        *,
        interface: str | None = "socketcan",
        channel: str | None = "can0",
        bitrate: int | None = None,
        bus: can.BusABC | None = None,
        eds: str | Path | None = None,
        clock: Clock | None = None,
        threaded: bool = True,
        timer: TimerChoice = "auto",
        zero_offset_rad: float = 0.0,
        expected_units_per_rev: int | None = None,
        sdo_timeout_s: float = 0.3,
        sdo_retries: int = 2,
        on_fault: FaultCallback | None = None,
        bus_timestamps: bool | None = None,
        bus_options: dict[str, object] | None = None,
    ) -> None:
        cia406.validate_node_id(node_id)
        if timer not in TIMER_CHOICES:
            raise ValueError(f"timer must be auto, cyclic_timer or event_timer, got {timer!r}")
        if not math.isfinite(zero_offset_rad):
            raise ValueError(f"zero offset must be finite, got {zero_offset_rad!r}")
        if not sdo_timeout_s > 0:
            raise ValueError(f"SDO timeout must be positive, got {sdo_timeout_s}")
        if int(sdo_retries) != sdo_retries or sdo_retries < 0:
            raise ValueError(f"SDO retries must be a whole number >= 0, got {sdo_retries!r}")
        self.node_id = node_id
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.threaded = threaded
        # Frame receive times are wall-clock based: they mean something on a real clock only.
        self.bus_timestamps = (
            isinstance(self.clock, MonotonicClock) if bus_timestamps is None else bus_timestamps
        )
        self.timer: TimerChoice = timer
        self.on_fault = on_fault
        self.stats = EncoderStats()
        self.faults: list[SensorFault] = []  # every fault reported, for the session record
        self.timer_object: str | None = None  # which object the period went to
        self.heartbeat_ms: int | None = None  # the node's producer heartbeat (None: none)
        self.identity: dict[str, int] = {}  # 0x1018 read at start (vendor id, serial, ...)
        self._zero_offset = float(zero_offset_rad)
        self._expected_units = expected_units_per_rev
        self._lock = threading.RLock()  # sample, stats and fault queue
        self._op_lock = threading.Lock()  # one SDO conversation at a time
        self._pending: collections.deque[SensorFault] = collections.deque()
        self._link_error: CanLinkError | None = None
        self._latest: AngleSample | None = None
        self._latest_position: int | None = None
        self._conversion: cia406.AngleConversion | None = None
        self._layout = cia406.TPDO1_DEFAULT_LAYOUT
        self._tpdo_cob_id = 0x180 + node_id
        self._period_ms: int | None = None
        self._running = False
        self._restart_pending = False
        self._configuring = False  # our own NMT pre-operational is not a state change
        self._recovery_cause = "restarted"
        self._error_register = 0  # 0x1001 as last told by the node (EMCY or start)
        self._closed = False
        self._wake = threading.Event()
        self._supervisor: threading.Thread | None = None

        self._own_bus = bus is None
        if bus is None:
            kwargs: dict[str, object] = {"interface": interface, "channel": channel}
            if interface == "slcan":
                kwargs |= SLCAN_DEFAULTS
                if not threaded:
                    kwargs["timeout"] = SLCAN_POLLED_READ_TIMEOUT_S
            if bitrate is not None:
                kwargs["bitrate"] = bitrate
            kwargs |= dict(bus_options or {})
            try:
                bus = can.Bus(**kwargs)
            except (can.CanError, OSError, ValueError) as exc:
                raise CanLinkError(f"cannot open CAN {interface}:{channel}: {exc}") from exc
        self._bus = bus
        self._network = canopen.Network(bus)
        self._network.NOTIFIER_CYCLE = _NOTIFIER_CYCLE
        self._network.listeners.insert(0, FrameListener(self._on_frame))
        # canopen sees only CiA 301 frames: 11-bit, <= 8 bytes, SDO answers of 8 bytes
        install_cia301_listener(self._network, sdo_ids=(0x580 + node_id,))
        try:
            self._node = self._network.add_node(node_id, str(eds or cia406.EDS_PATH))
        except Exception:
            if self._own_bus:
                bus.shutdown()
            raise
        self._node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
        # A request unanswered in time is sent again (`sdo_retries` times) before the transfer
        # is aborted: the configuration's SDOs are expedited reads and writes, so a repeat is
        # the same request, and one late answer (a busy host, a busy bus) no longer fails the
        # connect. python-canopen's MAX_RETRIES counts the first request too.
        self._node.sdo.MAX_RETRIES = 1 + int(sdo_retries)
        # EMCY and heartbeat/boot-up are handled by _classify with length checks; canopen's own
        # consumers would log struct errors for every malformed frame.
        self._network.unsubscribe(0x80 + node_id, self._node.emcy.on_emcy)
        self._network.unsubscribe(0x700 + node_id, self._node.nmt.on_heartbeat)
        if threaded:
            self._network.connect()  # starts the Notifier on the given bus

    # ----- AngleSensor -----
    def start(self, period_s: float) -> None:
        """Configure the node for a TPDO1 every `period_s` (whole ms) and start it."""
        ms = cia406.period_ms(period_s)
        self._raise_pending()
        if self._closed:
            raise RuntimeError("the encoder driver is closed")
        self._period_ms = ms
        error_register = self._configure()
        self._running = True
        self._check_error_register(error_register, "when started")
        if self.threaded and self._supervisor is None:
            self._supervisor = threading.Thread(
                target=self._supervise, name=f"can-encoder-{self.node_id}", daemon=True
            )
            self._supervisor.start()

    def latest(self) -> AngleSample | None:
        """The newest sample. In polled mode it first processes the frames received so far
        (poll), so a session runner that only knows AngleSensor still gets fresh samples."""
        if self.threaded or not self._running:
            self._raise_pending()
        else:
            self.poll()
        with self._lock:
            return self._latest

    def close(self) -> None:
        """Stop the node (NMT stop, best effort) and release the bus if this driver opened it."""
        if self._closed:
            return
        self._closed = True
        if self._running and self._link_error is None:
            try:
                self._node.nmt.state = "STOPPED"
            except Exception as exc:  # closing anyway; the node's own timeout covers it
                log.warning("NMT stop of encoder node %d failed: %s", self.node_id, exc)
        self._running = False
        self._wake.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout=2.0)
        if self._network.notifier is not None:
            self._network.notifier.stop(2.0)
        if self._own_bus:
            self._bus.shutdown()

    # ----- extras -----
    def poll(self) -> int:
        """Process the frames already received, in this thread (threaded=False); returns how
        many. With threaded=True frames are processed on the receive thread and this only
        checks for faults. Raises a pending fault."""
        self._raise_pending()
        if self.threaded:
            return 0
        n = 0
        with self._op_lock:
            while True:
                try:
                    if nothing_arrived(self._bus):  # an slcan port: no read of an empty tty
                        break
                    msg = self._bus.recv(timeout=0.0)
                except (can.CanError, OSError, ValueError) as exc:
                    self._link_failed(exc)
                    break
                if msg is None:
                    break
                n += 1
                for listener in self._network.listeners:
                    listener.on_message_received(msg)
        if self._restart_pending:
            self._recover()
        self._raise_pending()
        return n

    def check(self) -> None:
        """Raise the oldest pending fault, if any."""
        self._raise_pending()

    def latest_position(self) -> int | None:
        """The raw position value [counts] of the latest sample."""
        with self._lock:
            return self._latest_position

    @property
    def zero_offset_rad(self) -> float:
        return self._zero_offset

    def set_zero_offset(self, zero_offset_rad: float) -> None:
        if not math.isfinite(zero_offset_rad):
            raise ValueError(f"zero offset must be finite, got {zero_offset_rad!r}")
        with self._lock:
            self._zero_offset = float(zero_offset_rad)
            if self._conversion is not None:
                self._conversion = cia406.AngleConversion(
                    self._conversion.units_per_rev, self._zero_offset, self._conversion.total_range
                )

    def calibrate_zero(self, angle_rad: float = 0.0) -> float:
        """Set the zero offset so that the latest position reads `angle_rad`; returns it.
        Applies to later samples (the latest one keeps the angle it was received with)."""
        with self._lock:
            if self._conversion is None or self._latest_position is None:
                raise RuntimeError("no sample to calibrate against; start and receive first")
            conv = self._conversion.with_zero_at(self._latest_position, angle_rad)
            self._conversion = conv
            self._zero_offset = conv.zero_offset_rad
            return conv.zero_offset_rad

    @property
    def units_per_rev(self) -> int | None:
        return None if self._conversion is None else self._conversion.units_per_rev

    @property
    def period_s(self) -> float | None:
        return None if self._period_ms is None else self._period_ms / 1000.0

    def __enter__(self) -> CanEncoder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- configuration over SDO -----
    def _configure(self) -> int | None:
        """Run the start sequence; returns the node's error register 0x1001 (None: refused)."""
        assert self._period_ms is not None
        with self._op_lock, self._sdo_pump():
            self._configuring = True
            try:
                setup = configure_node(
                    self._node,
                    self._period_ms,
                    self.timer,
                    zero_offset_rad=self._zero_offset,
                    expected_units_per_rev=self._expected_units,
                )
            except CanLinkError as exc:
                self._link_failed(exc)
                raise
            finally:
                self._configuring = False
        self.timer_object = setup.timer_object
        self.heartbeat_ms = setup.heartbeat_ms
        self.identity = dict(setup.identity)
        with self._lock:
            self._conversion = setup.conversion
            self._layout = setup.layout
            self._tpdo_cob_id = setup.tpdo_cob_id
        return setup.error_register

    def _sdo_pump(self) -> contextlib.AbstractContextManager[None]:
        """In polled mode, deliver SDO answers while canopen's client blocks for them."""
        if self.threaded:
            return contextlib.nullcontext()
        return sdo_pump(self._bus, self._network.listeners, self._link_failed)

    # ----- recovery and faults -----
    def _recover(self) -> None:
        self._restart_pending = False
        cause = self._recovery_cause
        try:
            error_register = self._configure()
        except SensorFault as exc:
            self._report(
                EncoderRestarted(
                    f"encoder node {self.node_id} {cause}; re-configuration failed: {exc}",
                    recovered=False,
                )
            )
            if exc is not self._link_error:
                self._report(exc)
            return
        self._report(
            EncoderRestarted(
                f"encoder node {self.node_id} {cause}; re-configured ({self.timer_object} = "
                f"{self._period_ms} ms) and started again",
                recovered=True,
            )
        )
        self._check_error_register(error_register, f"after it {cause.split(' (')[0]}")

    def _supervise(self) -> None:
        while not self._closed:
            self._wake.wait(0.1)
            self._wake.clear()
            if self._closed:
                return
            notifier = self._network.notifier
            if notifier is not None and notifier.exception is not None:
                self._link_failed(notifier.exception)
                return
            if self._restart_pending:
                self._recover()

    def _link_failed(self, exc: BaseException) -> None:
        with self._lock:
            if self._link_error is not None:
                return
            self._link_error = (
                exc
                if isinstance(exc, CanLinkError)
                else CanLinkError(f"CAN link of encoder node {self.node_id}: {exc!r}")
            )
        self._report(self._link_error)

    def _report(self, fault: SensorFault) -> None:
        with self._lock:
            self.faults.append(fault)
            self._pending.append(fault)
        callback = self.on_fault
        if callback is not None:
            try:
                callback(fault)
            except Exception:  # the fault stays queued for the caller
                log.exception("on_fault callback failed for %r", fault)

    def _raise_pending(self) -> None:
        notifier = self._network.notifier
        if self._link_error is None and notifier is not None and notifier.exception is not None:
            self._link_failed(notifier.exception)
        with self._lock:
            if self._pending:
                raise self._pending.popleft()
            if self._link_error is not None:
                raise self._link_error

    # ---- each received frame ------------------------------------------------------------------
    # Every frame is classified once (`EncoderStats`): our TPDO1 becomes a sample only if its
    # length is the mapped length; heartbeat/boot-up (0x700 + node) must be one byte with a
    # CiA 301 state; an EMCY (0x80 + node) must be 8 bytes; error and remote frames are
    # counted, never decoded.
    def _on_frame(self, msg: can.Message) -> None:
        try:
            self._classify(msg)
        except Exception as exc:  # a bug must reach the session, not die in the Notifier
            log.exception("encoder frame handling failed")
            self._report(EncoderInternalError(f"frame handling failed: {exc!r}"))

    def _classify(self, msg: can.Message) -> None:
        fault: SensorFault | None = None
        with self._lock:
            self.stats.frames += 1
            cob = msg.arbitration_id
            ours = (self._tpdo_cob_id, 0x700 + self.node_id, 0x80 + self.node_id)
            if msg.is_error_frame:
                self.stats.error_frames += 1
            elif msg.is_remote_frame:
                self.stats.remote_frames += 1
            elif not is_cia301_frame(msg):  # extended id or FD: not a CiA 301 frame
                self.stats.malformed += cob in (*ours, 0x580 + self.node_id)
                self.stats.other += cob not in (*ours, 0x580 + self.node_id)
            elif cob == 0x580 + self.node_id and len(msg.data) != SDO_FRAME_LENGTH:
                self.stats.malformed += 1  # held back from canopen by Cia301Listener
            elif cob == self._tpdo_cob_id:
                self._on_tpdo(bytes(msg.data), msg.timestamp)
            elif cob == 0x700 + self.node_id:
                self._on_error_control(bytes(msg.data))
            elif cob == 0x80 + self.node_id:
                fault = self._on_emcy(bytes(msg.data), msg.timestamp)
            else:
                self.stats.other += 1
        if fault is not None:  # reported outside the lock: on_fault may call back into us
            self._report(fault)

    def _received_at(self, bus_time: float) -> float:
        """The frame's receive time on the driver's clock (see drivers.can_encoder)."""
        now = self.clock.now()
        if not self.bus_timestamps or not bus_time > 0:
            return now
        waited = time.time() - bus_time
        # A timestamp in the future (another time base, a wall clock stepped back) cannot say
        # how long the frame waited: the time of processing then. One in the past is kept
        # whatever its size: a wrong one makes samples look stale (trials stop), never fresh.
        return now - waited if waited > 0.0 else now

    def _on_tpdo(self, data: bytes, bus_time: float = 0.0) -> None:
        conversion = self._conversion
        if conversion is None:
            self.stats.other += 1  # not configured yet: not ours to judge
            return
        try:
            position = cia406.decode_position(data, self._layout)
            angle = conversion.angle(position)
        except cia406.Cia406Error:
            self.stats.malformed += 1
            return
        self._latest = AngleSample(angle, self._received_at(bus_time))
        self._latest_position = position
        self.stats.samples += 1

    def _on_error_control(self, data: bytes) -> None:
        if len(data) != 1 or (data[0] & 0x7F) not in (0, 4, 5, 127):
            self.stats.malformed += 1
            return
        self.stats.heartbeats += 1
        # A boot-up during a re-configuration means another restart: recover again after it.
        if data[0] == 0 and self._running:
            self.stats.restarts += 1
            self._recovery_cause = "restarted"
            self._restart_pending = True
            self._wake.set()
        elif data[0] & 0x7F in (4, 127) and self._running and not self._configuring:
            # CiA 301 heartbeat: the node left OPERATIONAL (someone's NMT stop or
            # pre-operational, a local fault): no TPDO will come; configure and start it again
            self.stats.left_operational += 1
            name = "STOPPED" if data[0] & 0x7F == 4 else "PRE-OPERATIONAL"
            self._recovery_cause = f"left OPERATIONAL (heartbeat: {name})"
            self._restart_pending = True
            self._wake.set()

    def _check_error_register(self, register: int | None, when: str) -> None:
        """An error register no EMCY explained is an EncoderEmergency: a STOPPED node raises
        its errors in 0x1001 but sends no EMCY (CiA 301). One already reported by EMCY is not
        reported again."""
        with self._lock:
            if register is None or register == self._error_register:
                return
            self._error_register = register
        if register:
            self._report(
                EncoderEmergency(
                    f"encoder node {self.node_id} error register 0x{register:02X} {when} "
                    "(an error it raised without an EMCY, e.g. while stopped)",
                    code=None,
                    register=register,
                )
            )

    def _on_emcy(self, data: bytes, timestamp: float) -> SensorFault | None:
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        error = EmcyError(int.from_bytes(data[0:2], "little"), data[2], data[3:8], timestamp)
        self.stats.emergencies += 1
        self._error_register = error.register
        if error.code == 0:  # "error reset / no error": the node cleared its errors
            return None
        return EncoderEmergency(
            f"encoder node {self.node_id} emergency 0x{error.code:04X} ({error.get_desc()}), "
            f"error register 0x{error.register:02X}",
            code=error.code,
            register=error.register,
        )
