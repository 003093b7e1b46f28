"""Elbow-angle sensor: a CiA 406 CANopen absolute encoder, through python-can and `canopen`.

CiA 301 (NMT, SDO, PDO configuration) is done by `canopen`; the encoder profile pieces (EDS,
TPDO1 layout and decoding, angle conversion) come from protocols.cia406.

Start sequence (`start`): NMT pre-operational; SDO reads of 0x1000 (must be a CiA 406 device),
0x6001 and 0x6002 (the conversion uses the device's own scaling); TPDO1 communication and mapping
read with canopen's PDO support (must be event-driven and carry 0x6004 as UNSIGNED32, byte-aligned);
SDO write of the period to 0x6200 cyclic timer, or to 0x1800 sub 5 TPDO1 event timer (`timer`:
"cyclic_timer", "event_timer", or "auto" = 0x6200 unless the node answers that it has no such
object); NMT start; and one SDO read of 0x6004. That last read is a barrier: the node handles
frames in order, so its answer proves the start command was processed before `start` returns.

Two receive modes (`threaded`):
- threaded=True (real rigs): canopen's Network runs python-can's Notifier thread; samples arrive
  on it. A supervisor thread re-configures a restarted node (SDO cannot run on the receive thread,
  which must deliver the answers) and watches for the receive thread dying (lost link).
- threaded=False (simulated sessions, tests): nothing runs in the background. `poll()` drains the
  frames already received in the calling thread, so with a ManualClock a run is a deterministic
  function of the calls made. With a Notifier, a frame sent by an emulator would be applied at a
  moment decided by the thread scheduler, so the sample seen by the next control step would vary
  from run to run. SDO exchanges (start, recovery) still need someone to deliver the answers
  while canopen's SDO client blocks; for their duration a short-lived Notifier is run.

Samples are stamped with the driver's Clock at reception (not the bus timestamp, which is on
another time base). Malformed frames are counted in `stats` and ignored, never turned into a
sample. Faults are SensorFault subclasses, passed to `on_fault` and raised once, oldest first, on
the caller's next call of start/latest/poll/is_stale/check; a lost link is raised on every call.
A node restart (boot-up while running) is re-configured and re-started, then reported as
`EncoderRestarted` (recovered or not): samples were missed and the session must decide.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TypeVar

import can
import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from canopen.sdo.base import SdoVariable

from drivers.base import AngleSample, AngleSensor, Clock, FaultCallback, MonotonicClock, SensorFault
from protocols import cia406

log = logging.getLogger(__name__)

T = TypeVar("T")
TimerChoice = Literal["auto", "cyclic_timer", "event_timer"]
ABORT_OBJECT_DOES_NOT_EXIST = 0x06020000
_TEMP_NOTIFIER_CYCLE = 0.005  # its stop() waits up to one cycle
_NOTIFIER_CYCLE = 0.1


def _set_raw(variable: SdoVariable, value: int) -> None:
    variable.raw = value


class EncoderNotResponding(SensorFault):
    """The node did not answer an SDO request in time."""


class EncoderConfigError(SensorFault):
    """The node refused a request or is not the encoder we can use (profile, mapping, scaling)."""


class EncoderRestarted(SensorFault):
    """The node sent a boot-up message while running (power cycle, reset, brown-out)."""

    def __init__(self, message: str, recovered: bool) -> None:
        super().__init__(message)
        self.recovered = recovered


class CanLinkError(SensorFault):
    """The CAN interface failed (bus off, interface gone, driver error)."""


class EncoderInternalError(SensorFault):
    """A bug in frame handling; reported rather than lost in the receive thread."""


@dataclass
class EncoderStats:
    frames: int = 0  # every frame seen
    samples: int = 0  # TPDOs turned into samples
    malformed: int = 0  # our TPDO or heartbeat COB-ID with a bad length or content
    error_frames: int = 0
    remote_frames: int = 0
    other: int = 0  # frames of other nodes or services (SDO answers included)
    restarts: int = 0

    @property
    def ignored(self) -> int:
        return self.malformed + self.error_frames + self.remote_frames


class _FrameListener(can.Listener):
    """Sees every frame before canopen does; has no on_error, so a bus error ends the Notifier
    thread with the exception kept in `notifier.exception` (checked by the driver)."""

    def __init__(self, owner: CanEncoder) -> None:
        self._owner = owner

    def on_message_received(self, msg: can.Message) -> None:
        self._owner._on_frame(msg)


class CanEncoder(AngleSensor):
    """A CiA 406 encoder node as an AngleSensor. See the module doc for modes and faults.

    bus: an open python-can bus to use (not shut down by close), else one is opened from
      interface/channel/bitrate. eds: the object dictionary (default: the shipped EDS).
    zero_offset_rad: calibrated offset subtracted from the encoder angle (see protocols.cia406).
    expected_units_per_rev: if given, the node's 0x6001 must equal it.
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
        on_fault: FaultCallback | None = None,
    ) -> None:
        cia406.validate_node_id(node_id)
        if timer not in ("auto", "cyclic_timer", "event_timer"):
            raise ValueError(f"timer must be auto, cyclic_timer or event_timer, got {timer!r}")
        if not math.isfinite(zero_offset_rad):
            raise ValueError(f"zero offset must be finite, got {zero_offset_rad!r}")
        if not sdo_timeout_s > 0:
            raise ValueError(f"SDO timeout must be positive, got {sdo_timeout_s}")
        self.node_id = node_id
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.threaded = threaded
        self.timer: TimerChoice = timer
        self.on_fault = on_fault
        self.stats = EncoderStats()
        self.faults: list[SensorFault] = []  # every fault reported, for the session record
        self.timer_object: str | None = None  # which object the period went to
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
        self._closed = False
        self._wake = threading.Event()
        self._supervisor: threading.Thread | None = None

        self._own_bus = bus is None
        if bus is None:
            kwargs: dict[str, object] = {"interface": interface, "channel": channel}
            if bitrate is not None:
                kwargs["bitrate"] = bitrate
            try:
                bus = can.Bus(**kwargs)
            except (can.CanError, OSError, ValueError) as exc:
                raise CanLinkError(f"cannot open CAN {interface}:{channel}: {exc}") from exc
        self._bus = bus
        self._network = canopen.Network(bus)
        self._network.NOTIFIER_CYCLE = _NOTIFIER_CYCLE
        self._network.listeners.insert(0, _FrameListener(self))
        self._node = self._network.add_node(node_id, str(eds or cia406.EDS_PATH))
        self._node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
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
        self._configure()
        self._running = True
        if self.threaded and self._supervisor is None:
            self._supervisor = threading.Thread(
                target=self._supervise, name=f"can-encoder-{self.node_id}", daemon=True
            )
            self._supervisor.start()

    def latest(self) -> AngleSample | None:
        self._raise_pending()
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
    def _configure(self) -> None:
        with self._op_lock, self._sdo_pump():
            self._configure_steps()

    def _configure_steps(self) -> None:
        assert self._period_ms is not None
        sdo = self._node.sdo
        self._node.nmt.state = "PRE-OPERATIONAL"
        device_type = self._sdo(lambda: sdo[cia406.OD_DEVICE_TYPE].raw, "0x1000")
        try:
            cia406.encoder_type(device_type)
        except cia406.Cia406Error as exc:
            raise EncoderConfigError(f"node {self.node_id}: {exc}") from exc
        units = self._sdo(lambda: sdo[cia406.OD_UNITS_PER_REV].raw, "0x6001")
        total = self._sdo(lambda: sdo[cia406.OD_TOTAL_RANGE].raw, "0x6002")
        if self._expected_units is not None and units != self._expected_units:
            raise EncoderConfigError(
                f"node {self.node_id} has {units} units per revolution, expected "
                f"{self._expected_units}"
            )
        try:
            conversion = cia406.AngleConversion(units, self._zero_offset, total)
        except ValueError as exc:
            raise EncoderConfigError(f"node {self.node_id} scaling: {exc}") from exc

        tpdo = self._node.tpdo[1]
        self._sdo(tpdo.read, "TPDO1 0x1800/0x1A00")
        if not tpdo.enabled:
            raise EncoderConfigError(f"node {self.node_id}: TPDO1 is disabled (0x1800 sub 1)")
        if tpdo.trans_type not in (254, 255):
            raise EncoderConfigError(
                f"node {self.node_id}: TPDO1 transmission type {tpdo.trans_type} is not event "
                "driven (254/255); SYNC-driven transmission is not supported"
            )
        try:
            layout = cia406.locate_position([(v.index, v.subindex, v.length) for v in tpdo.map])
        except cia406.MappingError as exc:
            raise EncoderConfigError(f"node {self.node_id} TPDO1 mapping: {exc}") from exc

        self.timer_object = self._write_period(self._period_ms)
        with self._lock:
            self._conversion = conversion
            self._layout = layout
            self._tpdo_cob_id = tpdo.cob_id
        self._node.nmt.state = "OPERATIONAL"
        self._sdo(lambda: sdo[cia406.OD_POSITION].raw, "0x6004 (start barrier)")

    def _write_period(self, ms: int) -> str:
        sdo = self._node.sdo
        if self.timer in ("auto", "cyclic_timer"):
            try:
                self._sdo(lambda: _set_raw(sdo[cia406.OD_CYCLIC_TIMER], ms), "write 0x6200")
                return "0x6200"
            except EncoderConfigError as exc:
                cause = exc.__cause__
                missing = (
                    isinstance(cause, SdoAbortedError) and cause.code == ABORT_OBJECT_DOES_NOT_EXIST
                )
                if self.timer == "cyclic_timer" or not missing:
                    raise
        event_timer = sdo[cia406.OD_TPDO1_COMM][cia406.SUB_EVENT_TIMER]
        self._sdo(lambda: _set_raw(event_timer, ms), "write 0x1800 sub 5")
        return "0x1800 sub 5"

    def _sdo(self, action: Callable[[], T], what: str) -> T:
        """Run one canopen SDO action, turning its errors into sensor faults."""
        try:
            return action()
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise self._sdo_fault(exc, what) from exc
        except (can.CanError, OSError) as exc:
            self._link_failed(exc)
            assert self._link_error is not None
            raise self._link_error from exc

    def _sdo_fault(self, exc: Exception, what: str) -> SensorFault:
        if isinstance(exc, SdoCommunicationError):
            return EncoderNotResponding(f"node {self.node_id} did not answer SDO {what}: {exc}")
        return EncoderConfigError(f"node {self.node_id} refused SDO {what}: {exc}")

    @contextlib.contextmanager
    def _sdo_pump(self) -> Iterator[None]:
        """In polled mode, deliver SDO answers while canopen's client blocks for them."""
        if self.threaded:
            yield
            return
        notifier = can.Notifier(self._bus, self._network.listeners, _TEMP_NOTIFIER_CYCLE)
        try:
            yield
        finally:
            notifier.stop(1.0)
            if notifier.exception is not None:
                self._link_failed(notifier.exception)

    # ----- reception (receive thread, or the caller's thread in poll) -----
    def _on_frame(self, msg: can.Message) -> None:
        try:
            self._classify(msg)
        except Exception as exc:  # a bug must reach the session, not die in the Notifier
            log.exception("encoder frame handling failed")
            self._report(EncoderInternalError(f"frame handling failed: {exc!r}"))

    def _classify(self, msg: can.Message) -> None:
        with self._lock:
            self.stats.frames += 1
            if msg.is_error_frame:
                self.stats.error_frames += 1
            elif msg.is_remote_frame:
                self.stats.remote_frames += 1
            elif msg.arbitration_id == self._tpdo_cob_id:
                self._on_tpdo(bytes(msg.data))
            elif msg.arbitration_id == 0x700 + self.node_id:
                self._on_error_control(bytes(msg.data))
            else:
                self.stats.other += 1

    def _on_tpdo(self, data: bytes) -> None:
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
        self._latest = AngleSample(angle, self.clock.now())
        self._latest_position = position
        self.stats.samples += 1

    def _on_error_control(self, data: bytes) -> None:
        if len(data) != 1 or (data[0] & 0x7F) not in (0, 4, 5, 127):
            self.stats.malformed += 1
            return
        # A boot-up during a re-configuration means another restart: recover again after it.
        if data[0] == 0 and self._running:
            self.stats.restarts += 1
            self._restart_pending = True
            self._wake.set()

    # ----- recovery and faults -----
    def _recover(self) -> None:
        self._restart_pending = False
        try:
            self._configure()
        except SensorFault as exc:
            self._report(
                EncoderRestarted(
                    f"encoder node {self.node_id} restarted; re-configuration failed: {exc}",
                    recovered=False,
                )
            )
            if exc is not self._link_error:
                self._report(exc)
            return
        self._report(
            EncoderRestarted(
                f"encoder node {self.node_id} restarted; re-configured ({self.timer_object} = "
                f"{self._period_ms} ms) and started again",
                recovered=True,
            )
        )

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
            self._link_error = CanLinkError(f"CAN link of encoder node {self.node_id}: {exc!r}")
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
