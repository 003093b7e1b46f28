"""Typed binary arrays: numpy arrays stored as (bytes, dtype, shape), round-tripping exactly.

The bytes are the C-ordered array in an explicit little-endian dtype (`'<f8'`, `'<i2'`, `'|u1'`
...), so a database written on one machine reads identically on any other. Only plain numeric
and boolean dtypes are accepted: object, string and structured arrays have no portable bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

# numpy kind codes we store: bool, signed int, unsigned int, float, complex.
_ALLOWED_KINDS = frozenset("biufc")


class ArrayError(ValueError):
    """An array that cannot be stored, or stored bytes that do not match their dtype and shape."""


@dataclass(frozen=True)
class EncodedArray:
    """The stored form of one array."""

    data: bytes
    dtype: str
    shape: tuple[int, ...]


def _little_endian(dtype: np.dtype[Any]) -> np.dtype[Any]:
    if dtype.kind not in _ALLOWED_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise ArrayError(f"cannot store arrays of dtype {dtype!s}; use a numeric or bool dtype")
    return dtype.newbyteorder("<") if dtype.itemsize > 1 else dtype


def encode_array(array: np.ndarray | Any) -> EncodedArray:
    """Encode `array` (any array-like of a numeric dtype) for storage."""
    arr = np.asarray(array)
    dtype = _little_endian(arr.dtype)
    data = np.ascontiguousarray(arr, dtype=dtype).tobytes(order="C")
    return EncodedArray(data=data, dtype=dtype.str, shape=tuple(int(n) for n in arr.shape))


def decode_array(data: bytes, dtype: str, shape: tuple[int, ...] | list[int]) -> np.ndarray:
    """Decode stored bytes back into a read-only array; a length mismatch is an ArrayError."""
    try:
        np_dtype = np.dtype(dtype)
    except TypeError as exc:
        raise ArrayError(f"stored dtype {dtype!r} is not a numpy dtype") from exc
    _little_endian(np_dtype)
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise ArrayError(f"stored shape {shape!r} must be a list of non-negative integers")
    shape = tuple(shape)
    expected = math.prod(shape) * np_dtype.itemsize
    if len(data) != expected:
        raise ArrayError(
            f"stored array has {len(data)} bytes but dtype {dtype} and shape {shape} "
            f"need {expected}: the record is damaged or was written by incompatible code"
        )
    arr = np.frombuffer(bytes(data), dtype=np_dtype).reshape(shape)
    return arr
