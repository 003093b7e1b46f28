"""What the CANopen encoder driver sees before canopen does: the counts of every frame
(`EncoderStats`, kept by the driver's classification, `drivers.can_encoder.driver`), the
listener that hands each frame to the driver (`FrameListener`), and the filter in front of
canopen.

`Cia301Listener` replaces canopen's own listener, which hands every data frame to canopen by
identifier alone. CiA 301 services use 11-bit identifiers (CAN base frame) of at most 8 bytes,
and an SDO frame always has 8 data bytes: a 29-bit frame whose number happens to be 0x581
is not our node's SDO answer, and an SDO answer shorter than 8 bytes makes canopen's client
raise struct.error in the middle of the start sequence. Such frames are counted as malformed
(or, for another service's extended frame, as other) and never reach canopen.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import can
import canopen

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


class FrameListener(can.Listener):
    """Sees every frame before canopen does; has no on_error, so a bus error ends the Notifier
    thread with the exception kept in `notifier.exception` (checked by the driver)."""

    def __init__(self, on_frame: Callable[[can.Message], None]) -> None:
        self._on_frame = on_frame

    def on_message_received(self, msg: can.Message) -> None:
        self._on_frame(msg)
