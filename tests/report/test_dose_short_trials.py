"""The dose of a session with trials stopped before or at their first sample (issue 21: the
TUI's end-of-session chart crashed on a trial aborted at sample 0, a timing abort on a busy
machine, with `cannot reshape array of size 0`)."""

from __future__ import annotations

import numpy as np
import pytest

from fesapp.report.dose import session_dose

CONFIG = {"task": {"Ts": 0.01}, "stimulation": {"frequency_hz": 25}}


def _trial(pw: list[float], mA: float = 30.0) -> dict[str, np.ndarray]:
    n = len(pw)
    return {
        "pulse_width_us": np.asarray(pw, float).reshape(n, 1),
        "current_ma": np.full((n, 1), mA),
        "time_s": np.arange(n) * 0.01,
    }


@pytest.mark.parametrize("shape", [(0, 1), (0,)])
def test_an_empty_trial_delivers_nothing_and_does_not_fail(shape):
    empty = {k: np.zeros(shape) for k in ("pulse_width_us", "current_ma")} | {"time_s": np.zeros(0)}
    alone = session_dose(CONFIG, [empty])
    assert (alone.stimulated_time_s, alone.stimulated_repetitions) == (0.0, 0)
    with_others = session_dose(CONFIG, [_trial([100, 100, 0]), empty, _trial([200])])
    assert with_others.stimulated_repetitions == 2
    assert with_others.stimulated_time_s == pytest.approx(0.03)
    assert with_others.max_pulse_width_us == 200
    # charge: (100 + 100 + 200) us x 30 mA x 25 Hz x 0.01 s = 3.0 uC
    assert with_others.channels[0].charge_uc == pytest.approx(3.0)
