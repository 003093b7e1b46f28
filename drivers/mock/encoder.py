"""A CiA 406 absolute encoder emulated on python-can's virtual bus, for tests, demos and training.

It serves the shipped EDS (protocols/eds/cia406_encoder.eds) like the real device: boot-up
message, NMT state machine, SDO server, TPDO1 with the position at the configured period (only
when operational), EMCY (pre-operational and operational only), optional producer heartbeat;
plus fault injection (noise, dropout, garbage
frames, emergency messages, power cycle).

What comes from `canopen` and what is added here. canopen's `LocalNode` gives the object
dictionary store and a complete SDO server (expedited and segmented transfers, abort codes,
read-only checks, size checks). It lacks, for an emulator of a real node:
- NMT slave behaviour: its NmtSlave neither sends a boot-up message nor enters pre-operational
  on a received "reset node", and does not restore the dictionary; so NMT is handled here.
- SDO gating by NMT state: it answers SDO in any state; a real node is silent when stopped.
- Value-range checks (LowLimit/HighLimit) on SDO writes; added as a write callback.
- Expedited writes without size indication (command 0x22, as in hardware.md's example) to an
  object shorter than 4 bytes: canopen aborts them; real nodes accept them.
- Time: it sends heartbeats and TPDOs with python-can's real-time periodic tasks, which a
  ManualClock cannot drive; here they are sent by `poll(now)`, deterministic under a
  ManualClock (the owner calls poll) and driven by a background thread in real time.

Threads: incoming frames (NMT, SDO) are handled as they arrive by the canopen Network's receive
thread, as a real node answers on its own. A driver can therefore complete SDO exchanges while
the test thread is blocked in it; time-driven output (TPDO, heartbeat, delayed boot-up) only
happens in poll(now).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import uuid
from dataclasses import dataclass
from typing import Literal

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from drivers.base import Clock, MonotonicClock
from drivers.can_encoder.reception import install_cia301_listener
from protocols import cia406

STATE_INITIALISING = 0
STATE_STOPPED = 4
STATE_OPERATIONAL = 5
STATE_PRE_OPERATIONAL = 127
STATE_NAMES = {
    STATE_INITIALISING: "INITIALISING",
    STATE_STOPPED: "STOPPED",
    STATE_OPERATIONAL: "OPERATIONAL",
    STATE_PRE_OPERATIONAL: "PRE-OPERATIONAL",
}
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMM = 1, 2, 0x80, 0x81, 0x82
ABORT_VALUE_TOO_HIGH = 0x06090031
ABORT_VALUE_TOO_LOW = 0x06090032
ABORT_INVALID_VALUE = 0x06090030

log = logging.getLogger(__name__)

# A ManualClock that jumps far ahead would otherwise queue an unbounded burst of TPDOs.
MAX_TPDO_BURST = 1000
GARBAGE_KINDS = (
    "empty_tpdo",
    "short_tpdo",
    "long_tpdo",
    "bad_heartbeat",
    "short_emcy",
    "foreign_id",
    "error_frame",
    "remote_frame",
)
TimerVariant = Literal["cyclic_timer", "event_timer"]
# CiA 301 services by NMT state: EMCY and SDO in PRE-OPERATIONAL and OPERATIONAL, PDO in
# OPERATIONAL only, NMT and heartbeat in every state after the boot-up.
EMCY_STATES = (STATE_PRE_OPERATIONAL, STATE_OPERATIONAL)


@dataclass(frozen=True)
class SentFrame:
    """A frame the emulator put on the bus, with the emulator clock's time."""

    time: float  # clock time when sent; for a TPDO, the time it was due (poll sends backlogs)
    can_id: int
    data: bytes
    kind: str  # "bootup", "tpdo", "heartbeat", "emcy", "garbage:<kind>"


class EncoderEmulator:
    """An emulated CiA 406 encoder node on `interface` (default virtual) `channel`.

    clock: time base of TPDO/heartbeat scheduling and dropouts (default MonotonicClock).
    background: run poll() on a thread (default: True for a MonotonicClock, else False: the
      owner calls poll(now), e.g. with a ManualClock).
    variant: "cyclic_timer" has 0x6200 (the period comes from it); "event_timer" emulates an
      encoder without 0x6200, whose period is TPDO1's event timer 0x1800 sub 5.
    noise_counts: standard deviation of Gaussian noise added to each reported position.
    """

    def __init__(
        self,
        channel: str,
        node_id: int = 1,
        *,
        clock: Clock | None = None,
        background: bool | None = None,
        variant: TimerVariant = "cyclic_timer",
        noise_counts: float = 0.0,
        seed: int = 0,
        interface: str = "virtual",
        boot: bool = True,
        record_limit: int = 100_000,
    ) -> None:
        cia406.validate_node_id(node_id)
        if variant not in ("cyclic_timer", "event_timer"):
            raise ValueError(f"variant must be 'cyclic_timer' or 'event_timer', got {variant!r}")
        self.node_id = node_id
        self.variant: TimerVariant = variant
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._lock = threading.RLock()
        self._rng = np.random.default_rng(seed)
        self.set_noise(noise_counts)
        self.sent: collections.deque[SentFrame] = collections.deque(maxlen=record_limit)

        od = canopen.import_od(str(cia406.EDS_PATH), node_id)
        if variant == "event_timer":
            del od[cia406.OD_CYCLIC_TIMER]
        self._node = canopen.LocalNode(node_id, od)
        # Heartbeats are produced by poll(now); canopen's NmtSlave would start a real-time
        # python-can periodic task on a 0x1017 write instead.
        self._node._write_callbacks.remove(self._node.nmt.on_write)
        self._node.add_write_callback(self._on_sdo_write)
        self._node.add_read_callback(self._on_sdo_read)

        self._state = STATE_INITIALISING
        self._shaft_counts = 0  # the physical shaft position in counts of one revolution
        self._preset_offset = 0  # set by writing 0x6003 (preset value)
        self._next_tpdo: float | None = None
        self._next_heartbeat: float | None = None
        self._dropout_until = -math.inf
        self._boot_at: float | None = None
        self.tpdo_count = 0
        self.tpdo_skipped = 0
        self.emcy_suppressed = 0  # errors whose EMCY the NMT state (or a dropout) withheld
        self.error: Exception | None = None  # what stopped the background thread, if anything

        self._network = canopen.Network(can.Bus(interface=interface, channel=channel))
        self._network.NOTIFIER_CYCLE = 0.05  # quick close; the thread wakes on every frame anyway
        self._network.add_node(self._node)
        # Replace canopen's NMT and SDO reception by the state-aware handlers below.
        self._network.unsubscribe(0, self._node.nmt.on_command)
        self._network.unsubscribe(self._node.sdo.rx_cobid, self._node.sdo.on_request)
        self._network.subscribe(0, self._on_nmt)
        self._network.subscribe(self._node.sdo.rx_cobid, self._on_sdo_request)
        # A real node takes only CiA 301 frames: 11-bit ids, SDO requests of 8 bytes
        install_cia301_listener(self._network, sdo_ids=(self._node.sdo.rx_cobid,))
        self._network.connect()
        self._closed = False

        if boot:
            self._boot()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if background if background is not None else isinstance(self.clock, MonotonicClock):
            self._thread = threading.Thread(
                target=self._run, name=f"encoder-emulator-{channel}", daemon=True
            )
            self._thread.start()

    # ----- state seen by tests and the arm -----
    @property
    def state(self) -> str:
        with self._lock:
            return STATE_NAMES[self._state]

    @property
    def units_per_rev(self) -> int:
        return self._od_value(cia406.OD_UNITS_PER_REV)

    @property
    def total_range(self) -> int:
        return self._od_value(cia406.OD_TOTAL_RANGE)

    @property
    def period_s(self) -> float | None:
        """The TPDO1 period currently configured over SDO; None when cyclic sending is off."""
        ms = self._period_ms()
        return ms / 1000.0 if ms else None

    @property
    def position(self) -> int:
        """The position value (0x6004) without noise."""
        with self._lock:
            return (self._shaft_counts + self._preset_offset) % self.total_range

    def set_position(self, counts: int) -> None:
        """Put the shaft where the (noise-free) position value reads `counts`."""
        total = self.total_range
        if not 0 <= counts < total:
            raise ValueError(f"position {counts} is outside the range 0-{total - 1}")
        with self._lock:
            self._shaft_counts = (counts - self._preset_offset) % total

    def set_angle(self, shaft_angle_rad: float) -> None:
        """Put the shaft at an angle [rad] of the encoder's own scale (0 at position 0)."""
        self.set_position(cia406.position_from_angle(shaft_angle_rad, self.units_per_rev))

    def set_noise(self, std_counts: float) -> None:
        if not math.isfinite(std_counts) or std_counts < 0:
            raise ValueError(f"noise must be a non-negative number of counts, got {std_counts}")
        self._noise = float(std_counts)

    # ----- fault injection -----
    def dropout(self, duration_s: float) -> None:
        """Go silent (no TPDO, heartbeat, EMCY or SDO answer; commands ignored) for `duration_s`."""
        if not duration_s > 0:
            raise ValueError(f"dropout duration must be positive, got {duration_s}")
        with self._lock:
            self._dropout_until = self.clock.now() + duration_s

    def restart(self, down_s: float = 0.0) -> None:
        """Simulated power cycle: dictionary back to defaults, silent for `down_s`, then boot-up
        (immediately when down_s is 0, otherwise at the first poll at or after it)."""
        if down_s < 0:
            raise ValueError(f"down time cannot be negative, got {down_s}")
        with self._lock:
            self._state = STATE_INITIALISING
            self._node.data_store.clear()
            self._preset_offset = 0
            self._next_tpdo = self._next_heartbeat = None
            if down_s == 0:
                self._boot()
            else:
                self._boot_at = self.clock.now() + down_s

    def emergency(self, code: int, register: int = 0x01, vendor: bytes = b"") -> bool:
        """An error occurs (code 0: "error reset", the errors are gone): the error register
        0x1001 is set (cleared), and an EMCY (0x80 + node: code, register, up to 5 vendor
        bytes) is sent if the NMT state allows it. CiA 301: the EMCY service exists in
        PRE-OPERATIONAL and OPERATIONAL only; a STOPPED node sends nothing but its heartbeat,
        an initialising one only its boot-up, a silent one (dropout) nothing. The error then
        stays in 0x1001 only (not sent later). Returns whether the EMCY was sent."""
        if not 0 <= code <= 0xFFFF or not 0 <= register <= 0xFF or len(vendor) > 5:
            raise ValueError(f"bad EMCY: code 0x{code:X}, register 0x{register:X}, {vendor!r}")
        register = 0 if code == 0 else register
        with self._lock:
            self._node.data_store.setdefault(cia406.OD_ERROR_REGISTER, {})[0] = bytes([register])
            if self._silent() or self._state not in EMCY_STATES:
                self.emcy_suppressed += 1
                return False
            data = code.to_bytes(2, "little") + bytes([register]) + vendor.ljust(5, b"\0")
            self._send(0x80 + self.node_id, data, "emcy")
            return True

    def inject_garbage(self, kinds: tuple[str, ...] = GARBAGE_KINDS) -> list[can.Message]:
        """Send one malformed frame of each kind in `kinds` (GARBAGE_KINDS); returns them."""
        tpdo_id = self._tpdo_cob_id()
        frames: list[can.Message] = []
        for kind in kinds:
            if kind == "empty_tpdo":
                msg = can.Message(arbitration_id=tpdo_id, data=b"", is_extended_id=False)
            elif kind == "short_tpdo":
                data = self._rng.integers(0, 256, 3).astype(np.uint8).tobytes()
                msg = can.Message(arbitration_id=tpdo_id, data=data, is_extended_id=False)
            elif kind == "long_tpdo":
                data = self._rng.integers(0, 256, 8).astype(np.uint8).tobytes()
                msg = can.Message(arbitration_id=tpdo_id, data=data, is_extended_id=False)
            elif kind == "bad_heartbeat":
                # Two bytes, first one 00: a receiver that ignores the length sees a boot-up.
                msg = can.Message(
                    arbitration_id=0x700 + self.node_id, data=b"\x00\xff", is_extended_id=False
                )
            elif kind == "short_emcy":
                msg = can.Message(
                    arbitration_id=0x80 + self.node_id, data=b"\x00\x50", is_extended_id=False
                )
            elif kind == "foreign_id":
                data = self._rng.integers(0, 256, 8).astype(np.uint8).tobytes()
                msg = can.Message(arbitration_id=0x555, data=data, is_extended_id=False)
            elif kind == "error_frame":
                msg = can.Message(arbitration_id=0, is_error_frame=True, is_extended_id=False)
            elif kind == "remote_frame":
                msg = can.Message(
                    arbitration_id=tpdo_id, is_remote_frame=True, dlc=4, is_extended_id=False
                )
            else:
                raise ValueError(f"unknown garbage kind {kind!r}; known: {GARBAGE_KINDS}")
            self._send_raw(msg, f"garbage:{kind}")
            frames.append(msg)
        return frames

    # ----- time -----
    def poll(self, now: float | None = None) -> int:
        """Send everything due up to `now` (default clock.now()): a pending boot-up, every TPDO1
        and heartbeat due. Returns the number of frames sent."""
        now = self.clock.now() if now is None else now
        sent = 0
        with self._lock:
            if now < self._dropout_until:
                # Nothing is owed after a dropout: the schedule restarts when it ends.
                self._next_tpdo = self._next_heartbeat = None
                return 0
            if self._boot_at is not None and now >= self._boot_at:
                self._boot()
                sent += 1
            ms = self._period_ms()
            if self._state == STATE_OPERATIONAL and ms and self._tpdo_enabled():
                period = ms / 1000.0
                if self._next_tpdo is None:
                    self._next_tpdo = now
                burst = 0
                while self._next_tpdo <= now:
                    if burst == MAX_TPDO_BURST:
                        missed = math.floor((now - self._next_tpdo) / period) + 1
                        self.tpdo_skipped += missed
                        self._next_tpdo += missed * period
                        break
                    self._send_tpdo(self._next_tpdo)
                    self._next_tpdo += period
                    burst += 1
                sent += burst
            else:
                self._next_tpdo = None
            hb_ms = self._od_value(cia406.OD_PRODUCER_HEARTBEAT)
            if hb_ms and self._state != STATE_INITIALISING:
                if self._next_heartbeat is None:
                    self._next_heartbeat = now
                while self._next_heartbeat <= now:
                    self._send(0x700 + self.node_id, bytes([self._state]), "heartbeat")
                    self._next_heartbeat += hb_ms / 1000.0
                    sent += 1
            else:
                self._next_heartbeat = None
        return sent

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._network.disconnect()

    def __enter__(self) -> EncoderEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- internals -----
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll()
            except Exception as exc:  # kept for the owner; the emulated node falls silent
                log.exception("encoder emulator poll failed")
                self.error = exc
                return
            ms = self._period_ms()
            wait = 0.05 if not ms else min(0.05, max(0.0005, ms / 4000.0))
            self._stop.wait(wait)

    def _silent(self) -> bool:
        return self.clock.now() < self._dropout_until

    def _boot(self) -> None:
        self._boot_at = None
        self._send(0x700 + self.node_id, b"\x00", "bootup")
        self._state = STATE_PRE_OPERATIONAL

    def _send(self, can_id: int, data: bytes, kind: str) -> None:
        self._send_raw(can.Message(arbitration_id=can_id, data=data, is_extended_id=False), kind)

    def _send_raw(self, msg: can.Message, kind: str, at: float | None = None) -> None:
        with self._network.send_lock:
            self._network.bus.send(msg)
        t = self.clock.now() if at is None else at
        self.sent.append(SentFrame(t, msg.arbitration_id, bytes(msg.data), kind))

    def _send_tpdo(self, due: float) -> None:
        data = cia406.encode_tpdo1(self._measured_position())
        msg = can.Message(arbitration_id=self._tpdo_cob_id(), data=data, is_extended_id=False)
        self._send_raw(msg, "tpdo", at=due)
        self.tpdo_count += 1

    def _measured_position(self) -> int:
        position = self.position
        if self._noise > 0:
            position = (position + round(self._rng.normal(0.0, self._noise))) % self.total_range
        return position

    def _od_value(self, index: int, subindex: int = 0) -> int:
        return self._node.object_dictionary.get_variable(index, subindex).decode_raw(
            self._node.get_data(index, subindex)
        )

    def _period_ms(self) -> int:
        if self.variant == "cyclic_timer":
            return self._od_value(cia406.OD_CYCLIC_TIMER)
        return self._od_value(cia406.OD_TPDO1_COMM, cia406.SUB_EVENT_TIMER)

    def _tpdo_cob_id(self) -> int:
        return self._od_value(cia406.OD_TPDO1_COMM, cia406.SUB_COB_ID) & 0x7FF

    def _tpdo_enabled(self) -> bool:
        cob = self._od_value(cia406.OD_TPDO1_COMM, cia406.SUB_COB_ID)
        ttype = self._od_value(cia406.OD_TPDO1_COMM, cia406.SUB_TRANSMISSION_TYPE)
        return not cob & (1 << 31) and ttype in (254, 255)

    # ---- the CiA 301 slave side: NMT commands and the NMT-state-gated SDO server on
    # canopen's LocalNode, with the value-range checks and size-less expedited downloads a
    # real node has and canopen's server lacks. Called on the canopen Network's receive
    # thread; its listener is drivers.can_encoder.reception.Cia301Listener, so only
    # base-format frames of at most 8 bytes, and SDO requests of exactly 8, reach these
    # handlers (CiA 301). ---------------------------------------------------------------
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 2:
            return
        command, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        with self._lock:
            if self._silent() or self._state == STATE_INITIALISING:
                return
            if command == NMT_START:
                self._state = STATE_OPERATIONAL
            elif command == NMT_STOP:
                self._state = STATE_STOPPED
            elif command == NMT_PRE_OPERATIONAL:
                self._state = STATE_PRE_OPERATIONAL
            elif command == NMT_RESET_NODE:
                self.restart()
            elif command == NMT_RESET_COMM:
                for index in [i for i in self._node.data_store if 0x1000 <= i <= 0x1FFF]:
                    del self._node.data_store[index]
                self._state = STATE_INITIALISING
                self._next_tpdo = self._next_heartbeat = None
                self._boot()

    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            if self._silent() or self._state in (STATE_INITIALISING, STATE_STOPPED):
                return
            self._node.sdo.on_request(can_id, self._sized_download(data), timestamp)

    def _sized_download(self, data: bytearray) -> bytearray:
        """An expedited download without size indication (0x22) carries 4 data bytes; real
        nodes accept it for a shorter object (hardware.md's `22 00 18 05 64 00 00 00`), but
        canopen's server then aborts with a length mismatch. State the size when the unused
        bytes are zero; otherwise let the server refuse the value."""
        if len(data) != 8 or data[0] != 0x22:
            return data
        index, subindex = int.from_bytes(data[1:3], "little"), data[3]
        try:
            var = self._node.object_dictionary.get_variable(index, subindex)
        except (KeyError, TypeError):
            var = None
        if var is None or var.data_type not in canopen.objectdictionary.INTEGER_TYPES:
            return data
        size = len(var) // 8
        if size >= 4 or any(data[4 + size : 8]):
            return data
        sized = bytearray(data)
        sized[0] = 0x23 | ((4 - size) << 2)
        return sized

    def _on_sdo_read(self, index: int, subindex: int, od: object) -> int | None:
        if index == cia406.OD_POSITION:
            return self._measured_position()
        return None

    def _on_sdo_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        var = self._node.object_dictionary.get_variable(index, subindex)
        value = var.decode_raw(data)
        if isinstance(value, int):
            if var.min is not None and value < var.min:
                raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
            if var.max is not None and value > var.max:
                raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        if index == cia406.OD_TOTAL_RANGE and value % self.units_per_rev:
            raise SdoAbortedError(ABORT_INVALID_VALUE)
        if index == cia406.OD_PRESET:
            if value >= self.total_range:
                raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
            # CiA 406: writing the preset makes the current position read the preset value.
            self._preset_offset = (value - self._shaft_counts) % self.total_range
        if (index, subindex) in (
            (cia406.OD_CYCLIC_TIMER, 0),
            (cia406.OD_TPDO1_COMM, cia406.SUB_EVENT_TIMER),
        ):
            self._next_tpdo = None  # a new period starts counting from the next poll


def unique_channel(prefix: str = "fesapp-encoder") -> str:
    """A virtual-bus channel name no other rig in this process uses."""
    return f"{prefix}-{uuid.uuid4().hex[:12]}"
