"""Step 8: the bank's selection with hysteresis and dwell (paper Table I, with a margin)."""

from __future__ import annotations

import numpy as np

from fesapp.control.switching import Selection, argmin_lowest


def select_with_hysteresis(
    k: int,
    residuals: np.ndarray,
    previous: Selection | None,
    hysteresis: float,
    dwell: int,
    force: bool,
) -> Selection:
    """Step 8. `q_f = argmin_i r_i` replaces the selected q only if it beats it by the margin,
    `r_qf < (1 - hysteresis) r_q`, and the dwell has passed; `force` (a detected change) takes
    it without either. The first selection is always taken."""
    q_f = argmin_lowest(residuals)
    if previous is None:
        return Selection(k, q_f, q_f, switched=False, last_switch=k)
    q = previous.q
    margin_ok = residuals[q_f] < (1.0 - hysteresis) * residuals[q]
    dwell_ok = k - previous.last_switch >= dwell
    if q_f != q and (force or (margin_ok and dwell_ok)):
        return Selection(k, q_f, q_f, switched=True, last_switch=k)
    return Selection(k, q_f, q, switched=False, last_switch=previous.last_switch)
