"""The Q-filter of robust ILC (fesapp.control.qfilter): `u_{k+1} = Q (u_k + L e_k)`, Q a
zero-phase low-pass, for rigs whose stimulation (pulses at 25 Hz, delays) the 100 Hz model gets
wrong in phase at high frequencies."""

import numpy as np
import pytest

from fesapp.control.bank import CandidateBank
from fesapp.control.config import CLINICAL_MODE, engine_config, with_options
from fesapp.control.engine import EmmilcEngine
from fesapp.control.qfilter import lowpass
from fesapp.control.reference import minimum_jerk

N, TS = 400, 0.01
GRID = {"zeta": [0.7, 1.0], "omega": [5, 8], "k": [0.3, 0.5], "T": [200, 320]}


def test_a_slow_reach_passes_unchanged_and_without_delay():
    r = minimum_jerk(2.0, 300, N)
    out = lowpass(r, 4.0, TS)
    # a 3 s minimum-jerk reach has nothing above 1 Hz; and zero phase: a delay of one sample
    # alone would be an error of 0.0125 rad at the reach's steepest point
    assert np.max(np.abs(out - r)) < 2e-3
    assert out[0, 0] == pytest.approx(0.0, abs=1e-6) and out[-1, 0] == pytest.approx(2.0, abs=1e-3)


def test_what_the_learning_cannot_get_right_is_removed():
    t = np.arange(N) * TS
    fast = 0.3 * np.sin(2 * np.pi * 10.0 * t)[:, None]  # 10 Hz: near the 12.5 Hz of 25 Hz pulses
    inner = slice(50, N - 50)  # away from the ends' reflection
    assert np.std(lowpass(fast, 4.0, TS)[inner]) < 0.05 * np.std(fast[inner])


@pytest.mark.parametrize("bad", [0.0, -1.0, 50.0, float("nan")])
def test_a_cutoff_outside_the_sample_rate_is_refused(bad):
    with pytest.raises(ValueError, match="q_filter_hz"):
        engine_config("clinical", q_filter_hz=bad)
    if np.isfinite(bad):
        with pytest.raises(ValueError, match="cutoff"):
            lowpass(np.zeros((N, 1)), bad, TS)


def _engines(**options):
    bank = CandidateBank.from_grid(GRID)
    base = engine_config(
        N=N, Ts=TS, kernel=(2.0,), Q=10.0, **{**CLINICAL_MODE, "check_after": None}
    )
    plain = EmmilcEngine(bank, base)
    filtered = EmmilcEngine(bank, with_options(base, **options))
    return plain, filtered


def test_the_next_input_is_the_filtered_learning_update_and_the_trial_runs_it():
    plain, filtered = _engines(q_filter_hz=4.0)
    rng = np.random.default_rng(3)
    y1 = minimum_jerk(1.2, 320, N)
    u2 = np.abs(rng.normal(1.0, 0.4, (N, 1)))
    y2 = minimum_jerk(1.9, 300, N) + 0.02 * rng.normal(size=(N, 1))
    for eng in (plain, filtered):
        eng.update(np.zeros((N, 1)), y1)
        eng.update(u2, y2)
    expected = lowpass(plain.next_input(), 4.0, TS)
    assert np.allclose(filtered.next_input(), expected, atol=1e-12)
    # sample by sample, with every request applied, the trial gives the planned input
    stepper = filtered.stepper()
    got = []
    for t in range(N):
        got.append(stepper.input(t))
        stepper.update(t, got[-1])
    assert np.allclose(np.array(got), expected, atol=1e-9)
    # where the rig clamps an input (FES cannot pull), the NOILC feedback still reacts
    stepper = filtered.stepper()
    for t in range(N):
        u = stepper.input(t)
        stepper.update(t, np.zeros_like(u) if t == 100 else u)
        if t == 101:
            assert not np.allclose(u, expected[101])
