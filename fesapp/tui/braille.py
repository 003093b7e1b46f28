"""Line plots in braille characters (2 x 4 dots per cell), as plain strings (no Textual here).

Enough for a live view of one trial: every dot column shows the minimum-to-maximum band of
the samples it covers, so a long trial drawn in a narrow panel keeps its peaks and no line
breaks into dots when it moves fast.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# Bit of each dot within a braille cell, indexed [row][column] (Unicode braille patterns).
_DOT = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
BLANK = chr(0x2800)


def braille_plot(
    series: Sequence[np.ndarray],
    length: int,
    width: int,
    height: int,
    y_range: tuple[float, float],
) -> list[list[tuple[str, int | None]]]:
    """Cells of a `width` x `height` plot: (character, index of the series drawn last there).

    `length` is the full x extent in samples (a running trial fills its plot from the left).
    Values outside `y_range` are drawn at its edge.
    """
    if width < 1 or height < 1:
        return []
    lo, hi = y_range
    if not hi > lo:
        hi = lo + 1.0
    dots_x, dots_y = width * 2, height * 4
    bits = np.zeros((height, width), dtype=np.int32)
    owner = np.full((height, width), -1, dtype=np.int32)
    length = max(int(length), 1)
    for s_index, values in enumerate(series):
        v = np.asarray(values, dtype=float).ravel()
        if v.size == 0:
            continue
        rows = np.clip(np.round((hi - v) / (hi - lo) * (dots_y - 1)), 0, dots_y - 1).astype(int)
        cols = np.minimum(np.arange(v.size) * dots_x // length, dots_x - 1)
        prev_row = None
        for col in np.unique(cols):
            band = rows[cols == col]
            top, bottom = int(band.min()), int(band.max())
            if prev_row is not None:  # join to the previous column: no gaps on steep lines
                top, bottom = min(top, prev_row), max(bottom, prev_row)
            for row in range(top, bottom + 1):
                cy, cx = row // 4, col // 2
                bits[cy, cx] |= _DOT[row % 4][col % 2]
                owner[cy, cx] = s_index
            prev_row = int(band[-1])
    return [
        [
            (chr(0x2800 + int(bits[y, x])), None if owner[y, x] < 0 else int(owner[y, x]))
            for x in range(width)
        ]
        for y in range(height)
    ]


def plot_text(cells: list[list[tuple[str, int | None]]]) -> str:
    """The plot as plain text lines (for tests and logs)."""
    return "\n".join("".join(ch for ch, _ in row) for row in cells)
