"""A per-trial bar chart as text lines (no Textual here): y axis with its unit, one column per
trial labelled with its number, aborted trials marked in place rather than left out."""

from __future__ import annotations

import math
from collections.abc import Sequence

EIGHTHS = " ▁▂▃▄▅▆▇█"
ABORTED = "✗"
NO_VALUE = "·"


def _nice_top(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^n at or above `value` (a readable axis top)."""
    if value <= 0 or not math.isfinite(value):
        return 1.0
    exp = math.floor(math.log10(value))
    for step in (1.0, 2.0, 2.5, 5.0, 10.0):
        top = step * 10**exp
        if top >= value - 1e-12:
            return top
    return 10.0 ** (exp + 1)


def bar_chart(
    values: Sequence[float | None],
    labels: Sequence[str],
    aborted: Sequence[bool],
    *,
    height: int = 6,
    width: int = 80,
    unit: str = "",
    column: int = 4,
) -> list[str]:
    """Lines of a bar chart: `height` rows of bars, then the axis, then the trial labels.

    A trial without a value shows ✗ when it was aborted, · otherwise. When the trials do not
    fit in `width`, the latest ones are shown (the axis says so)."""
    top = _nice_top(max((v for v in values if v is not None), default=0.0))
    axis_w = max(len(f"{top:g}"), len(unit)) + 1
    fit = max((width - axis_w - 1) // column, 1)
    start = max(len(values) - fit, 0)
    shown = range(start, len(values))
    rows: list[str] = []
    for r in range(height, 0, -1):  # row r covers ((r-1)/height, r/height] of the axis
        y_label = f"{top:g}" if r == height else ("0" if r == 1 else "")
        cells = []
        for i in shown:
            v = values[i]
            if v is None:
                mark = (ABORTED if aborted[i] else NO_VALUE) if r == 1 else " "
                cells.append(mark.center(column - 1) + " ")
                continue
            eighths = round(max(v, 0.0) / top * height * 8) - (r - 1) * 8
            block = EIGHTHS[max(0, min(eighths, 8))]
            if r == 1 and block == " ":
                block = EIGHTHS[1]  # a value of about 0 still shows where it is
            cells.append((block * (column - 2)).center(column - 1) + " ")
        rows.append(y_label.rjust(axis_w - 1) + "┤" + "".join(cells).rstrip())
    rows.append(" " * (axis_w - 1) + "└" + "─" * (column * len(shown)))
    label_line = "".join(str(labels[i])[: column - 1].center(column - 1) + " " for i in shown)
    rows.append(unit.rjust(axis_w - 1) + " " + label_line.rstrip())
    if start:
        rows.append(f"(trials {labels[start]}-{labels[-1]} of {len(values)} shown)")
    return rows
