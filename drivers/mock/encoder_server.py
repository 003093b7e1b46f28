"""The CiA 301 slave side of the encoder emulator (a mixin of
`drivers.mock.encoder.EncoderEmulator`, split out for size; it uses the emulator's state): NMT
commands and the NMT-state-gated SDO server on canopen's LocalNode, with the value-range checks
and size-less expedited downloads a real node has and canopen's server lacks (see
drivers.mock.encoder). Called on the canopen Network's receive thread.

The network's listener is `drivers.can_encoder.reception.Cia301Listener`, so only base-format frames
of at most 8 bytes, and SDO requests of exactly 8, reach these handlers (CiA 301).
"""

from __future__ import annotations

from typing import Any

import canopen
from canopen.sdo import SdoAbortedError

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


class NodeServer:
    """NMT and SDO handling of the encoder emulator (mixin)."""

    node_id: int
    _lock: Any
    _node: canopen.LocalNode
    _state: int
    _shaft_counts: int
    _preset_offset: int
    _next_tpdo: float | None
    _next_heartbeat: float | None
    _silent: Any
    restart: Any
    _boot: Any
    _measured_position: Any
    units_per_rev: int
    total_range: int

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
