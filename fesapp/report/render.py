"""Byte-stable rendering: fixed dates, metadata, number and time formats for every writer.

With SOURCE_DATE_EPOCH set (https://reproducible-builds.org/specs/source-date-epoch/), the
"generated at" time of every export is that instant, so two exports of one stored session are
byte-identical. Figures are saved with explicit dpi and colours (no dependence on a user's
matplotlibrc for those) and without the PNG 'Software' chunk.
"""

from __future__ import annotations

import datetime as dt
import io
import math
import os

import numpy as np
from matplotlib.figure import Figure

from fesapp import __version__

GENERATOR = f"fesapp {__version__}"
PNG_DPI = 100


class ReproducibilityError(ValueError):
    """SOURCE_DATE_EPOCH is set but is not a non-negative integer."""


def generated_at() -> dt.datetime:
    """SOURCE_DATE_EPOCH as a UTC time if set, else now (UTC, whole seconds)."""
    raw = os.environ.get("SOURCE_DATE_EPOCH")
    if raw is None or raw == "":
        return dt.datetime.now(dt.UTC).replace(microsecond=0)
    try:
        seconds = int(raw)
    except ValueError:
        seconds = -1
    if seconds < 0:
        raise ReproducibilityError(
            f"SOURCE_DATE_EPOCH must be a non-negative integer (seconds), got {raw!r}"
        )
    return dt.datetime.fromtimestamp(seconds, dt.UTC)


def iso(value: dt.datetime | None) -> str | None:
    """ISO 8601 in UTC ('2026-03-02T09:00:00+00:00'), None stays None."""
    return None if value is None else value.astimezone(dt.UTC).isoformat()


def when(value: dt.datetime | None) -> str:
    """A time for people to read: '2026-03-02 09:00:00 UTC', or a dash."""
    return "-" if value is None else value.astimezone(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def number(value: float | int | None, digits: int = 4) -> str:
    """A number for tables: integers as they are, floats with `digits` significant digits."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    value = float(value)
    if not math.isfinite(value):
        return str(value)
    return f"{value:.{digits}g}"


def exact(value: object) -> object:
    """A numpy or Python scalar as a plain JSON value that reads back to the stored value:
    ints stay ints, float32 becomes its shortest decimal, non-finite floats become None."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, np.float32 | np.float16):
        return float(str(value)) if np.isfinite(value) else None
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


def exact_list(values: np.ndarray) -> list:
    """An array as nested lists of `exact` values."""
    arr = np.asarray(values)
    if arr.ndim == 0:
        return exact(arr[()])  # type: ignore[return-value]
    if arr.ndim == 1:
        return [exact(v) for v in arr]
    return [exact_list(row) for row in arr]


def exact_text(value: object) -> str:
    """`exact` as CSV text: empty for missing or non-finite values."""
    plain = exact(value)
    if plain is None:
        return ""
    if isinstance(plain, bool):
        return "1" if plain else "0"
    return repr(plain) if isinstance(plain, float) else str(plain)


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG, without the 'Software' text chunk (nothing time- or host-dependent)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=PNG_DPI, facecolor="white", metadata={"Software": None})
    return buffer.getvalue()


def pdf_metadata(title: str, created: dt.datetime) -> dict[str, object]:
    return {
        "Title": title,
        "Creator": GENERATOR,
        "CreationDate": created,
        "ModDate": created,
    }
