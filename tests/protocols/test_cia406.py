import itertools
import math

import canopen
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols import cia406
from protocols.cia406 import AngleConversion, PositionLayout


def test_shipped_eds_loads_in_canopen_with_the_profile_objects() -> None:
    od = canopen.import_od(str(cia406.EDS_PATH), 5)
    assert od[0x1000].default == cia406.DEVICE_TYPE == 0x00010196
    assert cia406.encoder_type(od[0x1000].default) == cia406.ENCODER_TYPE_SINGLE_TURN
    assert od[0x1017].data_type == canopen.objectdictionary.UNSIGNED16
    assert od[0x1800][1].default == 0x180 + 5  # $NODEID+0x180 resolved
    assert od[0x1800][2].default == 254
    assert od[0x1800][5].name == "Event timer"
    assert od[0x1A00][0].default == 1
    assert od[0x1A00][1].default == cia406.POSITION_MAPPING_ENTRY == 0x60040020
    assert od[0x6004].data_type == canopen.objectdictionary.UNSIGNED32
    assert od[0x6004].pdo_mappable and not od[0x6004].writable
    assert od[0x6001].default == od[0x6002].default == 4096
    for index in (0x6000, 0x6001, 0x6002, 0x6003, 0x6200):
        assert od[index].writable, hex(index)
    assert od[0x6200].data_type == canopen.objectdictionary.UNSIGNED16


def test_shipped_mapping_locates_position_at_bytes_0_to_3() -> None:
    od = canopen.import_od(str(cia406.EDS_PATH), 1)
    entry = od[0x1A00][1].default
    layout = cia406.locate_position([(entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF)])
    assert layout == cia406.TPDO1_DEFAULT_LAYOUT == PositionLayout(0, 4)


def test_device_type_of_another_profile_is_rejected() -> None:
    with pytest.raises(cia406.Cia406Error, match="profile 402"):
        cia406.encoder_type(0x00020192)
    assert cia406.encoder_type(0x00020196) == cia406.ENCODER_TYPE_MULTI_TURN


def test_tpdo1_decode_golden_and_round_trip() -> None:
    assert cia406.decode_tpdo1(bytes([0x00, 0x08, 0x00, 0x00])) == 2048
    assert cia406.decode_tpdo1(bytes.fromhex("78563412")) == 0x12345678
    assert cia406.encode_tpdo1(0x12345678) == bytes.fromhex("78563412")
    assert cia406.decode_tpdo1(cia406.encode_tpdo1(0xFFFFFFFF)) == 0xFFFFFFFF


@pytest.mark.parametrize("length", [0, 1, 3])
def test_short_tpdo_is_a_specific_error(length: int) -> None:
    with pytest.raises(cia406.TpdoLengthError, match=f"too short: {length} bytes, mapping needs 4"):
        cia406.decode_tpdo1(bytes(length))


def test_long_tpdo_is_rejected_because_the_mapping_differs() -> None:
    with pytest.raises(cia406.TpdoLengthError, match="too long: 8 bytes"):
        cia406.decode_tpdo1(bytes(8))


def test_position_after_another_mapped_object() -> None:
    layout = cia406.locate_position([(0x6030, 1, 16), (0x6004, 0, 32)])  # speed, then position
    assert layout == PositionLayout(2, 6)
    assert cia406.decode_position(b"\xaa\xbb" + (1000).to_bytes(4, "little"), layout) == 1000


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ([(0x6030, 1, 16)], "does not contain 0x6004"),
        ([(0x6004, 0, 16)], "16 bits, expected 32"),
        ([(0x6000, 0, 4), (0x6004, 0, 32)], "not byte-aligned"),
        ([(0x6004, 0, 32), (0x6004, 0, 32)], "more than once"),
        ([(0x6004, 0, 32), (0x6030, 1, 32), (0x6001, 0, 8)], "more than 64"),
        ([(0x6004, 0, 0)], "has 0 bits"),
    ],
)
def test_bad_mappings_are_rejected(entries: list[tuple[int, int, int]], message: str) -> None:
    with pytest.raises(cia406.MappingError, match=message):
        cia406.locate_position(entries)


def test_angle_conversion_basic_points() -> None:
    conv = AngleConversion(4096)
    assert conv.angle(0) == 0.0
    assert conv.angle(1024) == pytest.approx(math.pi / 2)
    assert conv.angle(2048) == pytest.approx(math.pi)  # +pi is in the range, -pi is not
    assert conv.angle(3072) == pytest.approx(-math.pi / 2)
    assert conv.angle(4095) == pytest.approx(-2 * math.pi / 4096)


def test_multi_turn_positions_wrap_modulo_one_revolution() -> None:
    conv = AngleConversion(4096, total_range=4096 * 16)
    assert conv.angle(5 * 4096 + 1024) == pytest.approx(conv.angle(1024))
    with pytest.raises(cia406.Cia406Error, match="outside the range"):
        conv.angle(4096 * 16)
    with pytest.raises(ValueError, match="whole number of revolutions"):
        AngleConversion(4096, total_range=5000)


def test_crossing_the_encoder_zero_does_not_jump_by_two_pi() -> None:
    # Zero calibrated near the encoder's own zero: the joint moves 4090 -> 4095 -> 0 -> 5.
    conv = AngleConversion(4096, zero_offset_rad=-0.2)
    angles = [conv.angle(p) for p in [4090, 4095, 0, 5]]
    steps = [b - a for a, b in itertools.pairwise(angles)]
    assert all(0 < s < 0.01 for s in steps), steps


def test_zero_offset_and_calibration() -> None:
    conv = AngleConversion(4096, zero_offset_rad=math.pi / 2)
    assert conv.angle(1024) == pytest.approx(0.0)
    assert conv.angle(0) == pytest.approx(-math.pi / 2)
    calibrated = AngleConversion(4096).with_zero_at(3000, angle_rad=0.3)
    assert calibrated.angle(3000) == pytest.approx(0.3)
    assert calibrated.angle(3100) == pytest.approx(0.3 + 100 / 4096 * 2 * math.pi)


@given(
    st.integers(0, 2**32 - 1),
    st.integers(1, 1 << 16),
    st.floats(-20, 20, allow_nan=False),
)
def test_angle_is_always_in_half_open_interval(position: int, units: int, offset: float) -> None:
    angle = AngleConversion(units, offset).angle(position)
    assert -math.pi < angle <= math.pi


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = cia406.wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-6)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-6)


def test_wrap_angle_edges() -> None:
    assert cia406.wrap_angle(math.pi) == math.pi
    assert cia406.wrap_angle(-math.pi) == math.pi
    assert cia406.wrap_angle(-1e-20) == pytest.approx(0.0)


def test_position_from_angle_is_the_inverse_to_a_count() -> None:
    assert cia406.position_from_angle(math.pi / 2, 4096) == 1024
    assert cia406.position_from_angle(-math.pi / 2, 4096) == 3072
    assert cia406.position_from_angle(2 * math.pi, 4096) == 0
    conv = AngleConversion(4096)
    for p in (0, 1, 2047, 2048, 4095):
        assert cia406.position_from_angle(conv.shaft_angle(p), 4096) == p


def test_period_in_ms_validation() -> None:
    assert cia406.period_ms(0.01) == 10
    assert cia406.period_ms(0.001) == 1
    for bad in (0.0, -0.01, 0.0005, 70.0, 0.0105, math.nan):
        with pytest.raises(ValueError):
            cia406.period_ms(bad)


def test_bad_constructor_values_are_rejected() -> None:
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="units per revolution"):
            AngleConversion(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="zero offset"):
        AngleConversion(4096, math.inf)
    for node in (0, 128, "1"):
        with pytest.raises(ValueError, match="node id"):
            cia406.validate_node_id(node)  # type: ignore[arg-type]
