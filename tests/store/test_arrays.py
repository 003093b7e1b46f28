"""Typed binary arrays round-trip exactly, and damaged records are refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fesapp.store.arrays import ArrayError, decode_array, encode_array


def roundtrip(a: np.ndarray) -> np.ndarray:
    enc = encode_array(a)
    return decode_array(enc.data, enc.dtype, list(enc.shape))


@pytest.mark.parametrize(
    "array",
    [
        np.array([0.0, -0.0, 1e-308, np.inf, -np.inf, np.nan]),
        np.arange(12, dtype=np.int16).reshape(3, 4) - 6,
        np.array([0, 255], dtype=np.uint8),
        np.array([True, False]),
        np.array([1 + 2j, np.nan], dtype=np.complex128),
        np.linspace(0, 1, 7, dtype=np.float32),
        np.empty(0),
        np.empty((0, 3), dtype=np.int32),
        np.float64(3.5),
    ],
    ids=["f8-special", "i2-2d", "u1", "bool", "c16", "f4", "empty", "empty-2d", "scalar"],
)
def test_roundtrip_exact(array: np.ndarray) -> None:
    out = roundtrip(array)
    assert out.dtype == np.asarray(array).dtype.newbyteorder("=")
    assert out.shape == np.shape(array)
    assert out.tobytes() == np.asarray(array).tobytes()  # bit-exact, NaN payloads included


def test_nan_payload_and_negative_zero_survive() -> None:
    bits = np.array([0x7FF8000000000123, 0x8000000000000000], dtype=np.uint64)
    a = bits.view(np.float64)
    assert roundtrip(a).view(np.uint64).tolist() == bits.tolist()


def test_big_endian_and_non_contiguous_input_is_stored_little_endian_c_order() -> None:
    a = np.arange(6, dtype=">i4").reshape(2, 3).T
    enc = encode_array(a)
    assert enc.dtype == "<i4" and enc.shape == (3, 2)
    assert enc.data == np.ascontiguousarray(a, dtype="<i4").tobytes()
    np.testing.assert_array_equal(roundtrip(a), a)


def test_decoded_array_is_read_only() -> None:
    out = roundtrip(np.zeros(3))
    with pytest.raises(ValueError):
        out[0] = 1.0


def test_length_mismatch_is_refused_with_a_clear_error() -> None:
    enc = encode_array(np.arange(10.0))
    with pytest.raises(ArrayError, match=r"80 bytes.*need 88"):
        decode_array(enc.data, enc.dtype, [11])
    with pytest.raises(ArrayError, match="79 bytes"):
        decode_array(enc.data[:-1], enc.dtype, [10])


@pytest.mark.parametrize("bad", [np.array(["a"]), np.array([object()]), np.zeros(2, "i4,f8")])
def test_non_numeric_dtypes_are_refused(bad: np.ndarray) -> None:
    with pytest.raises(ArrayError, match="cannot store"):
        encode_array(bad)


def test_bad_stored_metadata_is_refused() -> None:
    with pytest.raises(ArrayError, match="not a numpy dtype"):
        decode_array(b"", "nonsense", [0])
    with pytest.raises(ArrayError, match="shape"):
        decode_array(b"", "<f8", [-1])


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        dtype=st.sampled_from(["<f8", ">f8", "<f4", "<i2", ">i8", "|u1", "|b1", "<c8"]),
        shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5),
    )
)
def test_roundtrip_property(array: np.ndarray) -> None:
    out = roundtrip(array)
    assert out.shape == array.shape
    assert out.tobytes() == array.astype(array.dtype.newbyteorder("<")).tobytes()
