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
    Values outside `y_range` are drawn at its edge. Vectorised: it runs on the UI thread at
    10 Hz next to the real-time loop, so it must stay well under a millisecond.
    """
    if width < 1 or height < 1:
        return []
    lo, hi = y_range
    if not hi > lo:
        hi = lo + 1.0
    dots_x, dots_y = width * 2, height * 4
    weights = np.array([[_DOT[r][c] for c in range(2)] for r in range(4)], dtype=np.int32)
    bits = np.zeros((height, width), dtype=np.int32)
    owner = np.full((height, width), -1, dtype=np.int32)
    length = max(int(length), 1)
    dot_rows = np.arange(dots_y)[:, None]
    for s_index, values in enumerate(series):
        v = np.asarray(values, dtype=float).ravel()[:length]
        if v.size == 0:
            continue
        v = np.nan_to_num(v, nan=lo, posinf=hi, neginf=lo)
        rows = np.clip(np.round((hi - v) / (hi - lo) * (dots_y - 1)), 0, dots_y - 1).astype(int)
        cols = np.minimum(np.arange(v.size) * dots_x // length, dots_x - 1)
        starts = np.flatnonzero(np.r_[True, cols[1:] != cols[:-1]])
        top = np.minimum.reduceat(rows, starts)
        bottom = np.maximum.reduceat(rows, starts)
        last = rows[np.r_[starts[1:] - 1, rows.size - 1]]
        # join each column to the previous one's last value: no gaps on steep lines
        top[1:] = np.minimum(top[1:], last[:-1])
        bottom[1:] = np.maximum(bottom[1:], last[:-1])
        grid = np.zeros((dots_y, dots_x), dtype=bool)
        grid[:, cols[starts]] = (dot_rows >= top) & (dot_rows <= bottom)
        cell_bits = (grid.reshape(height, 4, width, 2) * weights[None, :, None, :]).sum(axis=(1, 3))
        bits |= cell_bits
        owner[cell_bits > 0] = s_index
    chars = np.vectorize(lambda b: chr(0x2800 + int(b)), otypes=[object])(bits)
    return [
        [(chars[y, x], None if owner[y, x] < 0 else int(owner[y, x])) for x in range(width)]
        for y in range(height)
    ]


def plot_text(cells: list[list[tuple[str, int | None]]]) -> str:
    """The plot as plain text lines (for tests and logs)."""
    return "\n".join("".join(ch for ch, _ in row) for row in cells)
