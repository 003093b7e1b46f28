"""Missing samples: deadlines the loop missed (a stall of the host), and what learning does with
a trial that has them (issue 24).

Sample k of a trial is always time k T. A deadline the loop could not keep (the schedule woke
later than the next deadline) is a missing sample: its angle is unknown (NaN in the trial's
record, null in the export), its input is what the stimulator kept delivering (the last pulse
width, held by the device), and no sample after it is shifted.

Policy between trials (`assess`): a trial whose missing samples are all in short interior gaps
(at most MAX_FILL_GAP consecutive samples, at most MAX_FILL_TOTAL in the trial, each with a
measured sample on both sides) is learnt from with those angles filled by linear interpolation
between the measured neighbours (bounded interpolation; at 100 Hz a 20 ms gap, far shorter than
the movement's time constants), unless it is a check trial, whose only use is to measure k
(a k is never measured on a trial with missing samples). Any other trial with missing samples
is not used for learning
and identification: the engine does not see it (no ILC update, no bank residuals, no fit, no k
from it), and the next trial repeats the previous trial's input plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesapp.missing_wording import INTERPOLATED, NOT_USED, USED, missing_sentence

__all__ = ["INTERPOLATED", "NOT_USED", "USED", "MissingSamples", "assess", "gaps", "interpolate"]

MAX_FILL_GAP = 2  # samples: the longest gap filled by interpolation
MAX_FILL_TOTAL = 4  # samples: the most missing samples a trial may have and still be learnt from


@dataclass(frozen=True)
class MissingSamples:
    """The missing samples of one trial and what learning does with the trial."""

    count: int
    longest_gap: int  # samples
    period_s: float
    use: str  # USED (none missing), INTERPOLATED or NOT_USED

    @property
    def longest_gap_ms(self) -> float:
        return self.longest_gap * self.period_s * 1000.0

    @property
    def learnable(self) -> bool:
        return self.use != NOT_USED

    def sentence(self, complete: bool = True) -> str:
        """What the therapist reads, e.g. '12 samples missed (a 120 ms stall); not used for
        learning'; empty when none was missed. An aborted trial (`complete` False) is never
        learnt from anyway: the sentence then says only what was missed."""
        return missing_sentence(self.count, self.longest_gap_ms, self.use if complete else None)


def gaps(missing: np.ndarray) -> list[tuple[int, int]]:
    """The runs of missing samples as (first index, length)."""
    m = np.asarray(missing, dtype=bool).ravel()
    if not m.any():
        return []
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(s), int(e - s)) for s, e in zip(starts, ends, strict=True)]


def assess(missing: np.ndarray, period_s: float, measures_k: bool = False) -> MissingSamples:
    """The trial's missing samples and the policy's decision (module docstring). A trial that
    `measures_k` (a check trial: it teaches k and nothing else) is never interpolated: a k is
    never measured on a trial with missing samples."""
    m = np.asarray(missing, dtype=bool).ravel()
    runs = gaps(m)
    count = int(m.sum())
    longest = max((n for _, n in runs), default=0)
    if not count:
        return MissingSamples(0, 0, period_s, USED)
    interior = all(s > 0 and s + n < len(m) for s, n in runs)
    fill = interior and longest <= MAX_FILL_GAP and count <= MAX_FILL_TOTAL and not measures_k
    return MissingSamples(count, longest, period_s, INTERPOLATED if fill else NOT_USED)


def interpolate(angle: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """The angle (n, channels) with its missing samples filled linearly between the measured
    neighbours (only for a trial `assess` found INTERPOLATED)."""
    y = np.array(angle, dtype=float, copy=True)
    m = np.asarray(missing, dtype=bool).ravel()
    if not m.any():
        return y
    idx = np.arange(len(m))
    for c in range(y.shape[1]):
        y[m, c] = np.interp(idx[m], idx[~m], y[~m, c])
    return y
