"""What the CANopen encoder driver does with each received frame (a mixin of
`drivers.can_encoder.CanEncoder`, split out for size; it uses the driver's state), and the
filter in front of canopen.

Every frame is classified once (`EncoderStats`): our TPDO1 becomes a sample only if its length
is the mapped length; heartbeat/boot-up (0x700 + node) must be one byte with a CiA 301 state;
an EMCY (0x80 + node) must be 8 bytes; error and remote frames are counted, never decoded.

`Cia301Listener` replaces canopen's own listener, which hands every data frame to canopen by
identifier alone. CiA 301 services use 11-bit identifiers (CAN base frame) of at most 8 bytes,
and an SDO frame always has 8 data bytes: a 29-bit frame whose number happens to be 0x581
is not our node's SDO answer, and an SDO answer shorter than 8 bytes makes canopen's client
raise struct.error in the middle of the start sequence. Such frames are counted as malformed
(or, for another service's extended frame, as other) and never reach canopen.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import canopen
from canopen.emcy import EmcyError

from drivers.base import AngleSample, SensorFault
from drivers.can_encoder_setup import EncoderEmergency, EncoderInternalError
from protocols import cia406

log = logging.getLogger("drivers.can_encoder")
SDO_FRAME_LENGTH = 8  # CiA 301: every SDO request and response carries 8 data bytes
CAN_DATA_MAX = 8  # classic CAN; CiA 301 (not CiA 1301 CANopen FD)


@dataclass
class EncoderStats:
    frames: int = 0  # every frame seen
    samples: int = 0  # TPDOs turned into samples
    malformed: int = 0  # our TPDO, heartbeat, EMCY or SDO COB-ID with a bad length or content
    error_frames: int = 0
    remote_frames: int = 0
    other: int = 0  # frames of other nodes or services (SDO answers, extended ids included)
    restarts: int = 0
    emergencies: int = 0  # EMCY frames (including "error reset")
    heartbeats: int = 0  # well-formed heartbeat and boot-up frames of our node
    left_operational: int = 0  # heartbeats saying STOPPED / PRE-OPERATIONAL while running

    @property
    def ignored(self) -> int:
        return self.malformed + self.error_frames + self.remote_frames


def is_cia301_frame(msg: can.Message) -> bool:
    """A frame a CiA 301 node can have sent: a base-format (11-bit) data frame of at most 8
    bytes (error and remote frames are not data)."""
    return not (
        msg.is_error_frame
        or msg.is_remote_frame
        or msg.is_extended_id
        or getattr(msg, "is_fd", False)
        or len(msg.data) > CAN_DATA_MAX
    )


class Cia301Listener(canopen.network.MessageListener):
    """canopen's listener, passing on only frames `is_cia301_frame` accepts and, on the SDO
    identifiers given, only 8-byte frames. `on_dropped` sees each frame held back."""

    def __init__(
        self,
        network: canopen.Network,
        sdo_ids: tuple[int, ...] = (),
        on_dropped: Callable[[can.Message], None] | None = None,
    ) -> None:
        super().__init__(network)
        self.sdo_ids = frozenset(sdo_ids)
        self.on_dropped = on_dropped

    def on_message_received(self, msg: can.Message) -> None:
        bad_sdo = msg.arbitration_id in self.sdo_ids and len(msg.data) != SDO_FRAME_LENGTH
        if not is_cia301_frame(msg) or bad_sdo:
            if self.on_dropped is not None and not (msg.is_error_frame or msg.is_remote_frame):
                self.on_dropped(msg)
            return
        super().on_message_received(msg)


def install_cia301_listener(
    network: canopen.Network,
    sdo_ids: tuple[int, ...] = (),
    on_dropped: Callable[[can.Message], None] | None = None,
) -> Cia301Listener:
    """Put a Cia301Listener where canopen's MessageListener was (before connect())."""
    listener = Cia301Listener(network, sdo_ids, on_dropped)
    for i, old in enumerate(network.listeners):
        if type(old) is canopen.network.MessageListener:
            network.listeners[i] = listener
            return listener
    network.listeners.append(listener)
    return listener


class _FrameListener(can.Listener):
    """Sees every frame before canopen does; has no on_error, so a bus error ends the Notifier
    thread with the exception kept in `notifier.exception` (checked by the driver)."""

    def __init__(self, owner: Reception) -> None:
        self._owner = owner

    def on_message_received(self, msg: can.Message) -> None:
        self._owner._on_frame(msg)


class Reception:
    """Frame classification of the CANopen encoder driver (mixin)."""

    node_id: int
    stats: EncoderStats
    clock: Any
    bus_timestamps: bool
    _lock: Any
    _conversion: cia406.AngleConversion | None
    _layout: cia406.PositionLayout
    _tpdo_cob_id: int
    _latest: AngleSample | None
    _latest_position: int | None
    _running: bool
    _restart_pending: bool
    _configuring: bool
    _recovery_cause: str
    _error_register: int
    _wake: Any
    _report: Callable[[SensorFault], None]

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
