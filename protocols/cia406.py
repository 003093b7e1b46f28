"""CiA 406 (CANopen encoder profile) pieces that the `canopen` package does not provide.

`canopen` (on python-can) does all of CiA 301: NMT, SDO client and server, PDO configuration,
heartbeat, EDS parsing. What is left for an angle encoder, and lives here, pure (no IO, no threads,
no clocks):

- the encoder's object dictionary, shipped as `eds/cia406_encoder.eds` (`EDS_PATH`; `canopen`
  loads it), and the object indices of the profile;
- the TPDO1 payload: where 0x6004 position value sits in the mapped PDO (`locate_position`) and
  its strict decoding (`decode_position`, `decode_tpdo1`) with a specific error for a short or
  over-long payload;
- position <-> angle conversion with wrap-around and a calibrated zero offset (`AngleConversion`).

Angle convention (documented choice): the joint angle is
    wrap((position mod units_per_rev) / units_per_rev * 2 pi - zero_offset_rad)
with wrap() into (-pi, pi]. Wrapping after the offset means a joint that crosses the encoder's
own zero (e.g. position 4095 -> 0) does not jump by 2 pi: the jump lands at +-pi, i.e. half a turn
away from the calibrated zero, which an elbow (range about 0-2.6 rad) never reaches.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

EDS_PATH: Path = Path(__file__).with_name("eds") / "cia406_encoder.eds"

PROFILE_NUMBER = 406
# 0x1000 device type: low 16 bits = profile number, high 16 bits = CiA 406 encoder type.
ENCODER_TYPE_SINGLE_TURN = 1
ENCODER_TYPE_MULTI_TURN = 2
DEVICE_TYPE = (ENCODER_TYPE_SINGLE_TURN << 16) | PROFILE_NUMBER  # 0x00010196, as in the EDS

# Object indices (CiA 301 communication area and CiA 406 profile area).
OD_DEVICE_TYPE = 0x1000
OD_ERROR_REGISTER = 0x1001  # CiA 301, mandatory; bit 0 "generic error" while any error is present
OD_PRODUCER_HEARTBEAT = 0x1017
OD_TPDO1_COMM = 0x1800
OD_TPDO1_MAPPING = 0x1A00
SUB_COB_ID = 1
SUB_TRANSMISSION_TYPE = 2
SUB_EVENT_TIMER = 5
OD_OPERATING_PARAMETERS = 0x6000
OD_UNITS_PER_REV = 0x6001
OD_TOTAL_RANGE = 0x6002
OD_PRESET = 0x6003
OD_POSITION = 0x6004
OD_CYCLIC_TIMER = 0x6200

POSITION_BITS = 32
POSITION_MAPPING_ENTRY = (OD_POSITION << 16) | (0 << 8) | POSITION_BITS  # 0x60040020
TIMER_MAX_MS = 0xFFFF  # both 0x6200 and 0x1800 sub 5 are UNSIGNED16 milliseconds
TWO_PI = 2.0 * math.pi


class Cia406Error(ValueError):
    """Encoder data that does not fit the profile (bad payload, mapping, device type...)."""


class TpdoLengthError(Cia406Error):
    """A TPDO whose length differs from its mapping: not processed (CiA 301 EMCY 0x8210/0x8220)."""


class MappingError(Cia406Error):
    """A TPDO mapping from which the position value cannot be read."""


def validate_node_id(node_id: int) -> int:
    if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
        raise ValueError(f"CANopen node id must be an integer 1-127, got {node_id!r}")
    return node_id


def encoder_type(device_type: int) -> int:
    """The CiA 406 encoder type from an 0x1000 value; Cia406Error if it is not a 406 device."""
    if device_type & 0xFFFF != PROFILE_NUMBER:
        raise Cia406Error(
            f"device type 0x{device_type:08X} is profile {device_type & 0xFFFF}, not CiA 406"
        )
    return (device_type >> 16) & 0xFFFF


def period_ms(period_s: float) -> int:
    """A cyclic period in seconds as the profile's whole-millisecond UNSIGNED16 timer value."""
    if not math.isfinite(period_s) or period_s <= 0:
        raise ValueError(f"period must be a positive number of seconds, got {period_s!r}")
    ms = round(period_s * 1000.0)
    if not 1 <= ms <= TIMER_MAX_MS:
        raise ValueError(f"period {period_s} s is outside the timer range 1-{TIMER_MAX_MS} ms")
    if abs(ms - period_s * 1000.0) > 1e-6:
        raise ValueError(f"period {period_s} s is not a whole number of milliseconds")
    return ms


@dataclass(frozen=True)
class PositionLayout:
    """Where the 32-bit position value sits in a TPDO: byte offset and total PDO length."""

    offset: int = 0
    length: int = 4

    def __post_init__(self) -> None:
        if not 0 <= self.offset <= self.length - 4 or self.length > 8:
            raise MappingError(f"position at byte {self.offset} does not fit {self.length} bytes")


TPDO1_DEFAULT_LAYOUT = PositionLayout(0, 4)


def locate_position(entries: Sequence[tuple[int, int, int]]) -> PositionLayout:
    """Find 0x6004 in a PDO mapping given as (index, subindex, bits) entries in order.

    The position must be mapped once, as 32 bits, byte-aligned; the PDO must fit 8 bytes.
    """
    offset_bits = 0
    found: int | None = None
    for index, subindex, bits in entries:
        if bits <= 0:
            raise MappingError(f"mapping entry 0x{index:04X}:{subindex} has {bits} bits")
        if index == OD_POSITION and subindex == 0:
            if bits != POSITION_BITS:
                raise MappingError(f"0x6004 is mapped with {bits} bits, expected 32 (UNSIGNED32)")
            if offset_bits % 8:
                raise MappingError(f"0x6004 is mapped at bit {offset_bits}, not byte-aligned")
            if found is not None:
                raise MappingError("0x6004 is mapped more than once")
            found = offset_bits // 8
        offset_bits += bits
    if found is None:
        raise MappingError("the TPDO mapping does not contain 0x6004 position value")
    if offset_bits > 64:
        raise MappingError(f"the TPDO mapping has {offset_bits} bits, more than 64")
    return PositionLayout(found, (offset_bits + 7) // 8)


def decode_position(data: bytes | bytearray, layout: PositionLayout = TPDO1_DEFAULT_LAYOUT) -> int:
    """The UNSIGNED32 little-endian position value from a TPDO payload.

    The payload length must equal the mapped length: a shorter frame cannot hold the value and a
    longer one means the mapping on the bus is not the one configured, so both are rejected.
    """
    if len(data) != layout.length:
        kind = "short" if len(data) < layout.length else "long"
        raise TpdoLengthError(
            f"TPDO payload too {kind}: {len(data)} bytes, mapping needs {layout.length}"
        )
    return struct.unpack_from("<I", data, layout.offset)[0]


def decode_tpdo1(data: bytes | bytearray) -> int:
    """TPDO1 of the shipped EDS: position value as u32 LE in bytes 0-3, nothing else."""
    return decode_position(data, TPDO1_DEFAULT_LAYOUT)


def encode_tpdo1(position: int) -> bytes:
    if not 0 <= position <= 0xFFFFFFFF:
        raise ValueError(f"position {position} does not fit UNSIGNED32")
    return struct.pack("<I", position)


def wrap_angle(angle_rad: float) -> float:
    """Wrap into (-pi, pi]."""
    wrapped = math.pi - ((math.pi - angle_rad) % TWO_PI)
    # Float modulo can return exactly 2 pi for tiny negative arguments; keep the interval half-open.
    if wrapped <= -math.pi:
        wrapped += TWO_PI
    return wrapped


def position_from_angle(shaft_angle_rad: float, units_per_rev: int) -> int:
    """The single-turn position [counts] of a shaft angle (nearest count, mod units_per_rev)."""
    _check_units(units_per_rev)
    if not math.isfinite(shaft_angle_rad):
        raise ValueError(f"angle must be finite, got {shaft_angle_rad!r}")
    return round(shaft_angle_rad / TWO_PI * units_per_rev) % units_per_rev


def _check_units(units_per_rev: int) -> None:
    if isinstance(units_per_rev, bool) or not isinstance(units_per_rev, int) or units_per_rev < 1:
        raise ValueError(f"units per revolution must be a positive integer, got {units_per_rev!r}")


@dataclass(frozen=True)
class AngleConversion:
    """Position [counts] -> joint angle [rad] in (-pi, pi]; see the module doc for the formula.

    `total_range` (0x6002), if given, bounds valid positions: a value at or above it is not a
    reading of this encoder. It must be a whole number of revolutions, otherwise the modulo would
    jump where the multi-turn counter wraps.
    """

    units_per_rev: int
    zero_offset_rad: float = 0.0
    total_range: int | None = None

    def __post_init__(self) -> None:
        _check_units(self.units_per_rev)
        if not math.isfinite(self.zero_offset_rad):
            raise ValueError(f"zero offset must be finite, got {self.zero_offset_rad!r}")
        if self.total_range is not None and (
            self.total_range < self.units_per_rev or self.total_range % self.units_per_rev
        ):
            raise ValueError(
                f"total range {self.total_range} is not a whole number of revolutions of "
                f"{self.units_per_rev} counts"
            )

    def shaft_angle(self, position: int) -> float:
        """The raw encoder angle in [0, 2 pi), before the zero offset."""
        if position < 0 or (self.total_range is not None and position >= self.total_range):
            raise Cia406Error(f"position {position} is outside the range 0-{self.total_range}")
        return (position % self.units_per_rev) / self.units_per_rev * TWO_PI

    def angle(self, position: int) -> float:
        return wrap_angle(self.shaft_angle(position) - self.zero_offset_rad)

    def with_zero_at(self, position: int, angle_rad: float = 0.0) -> AngleConversion:
        """Calibration: the conversion under which `position` reads `angle_rad`."""
        offset = wrap_angle(self.shaft_angle(position) - angle_rad)
        return AngleConversion(self.units_per_rev, offset, self.total_range)
