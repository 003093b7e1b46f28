import numpy as np
import pytest

from fesapp.control.bank import CandidateBank
from fesapp.control.dwell import auto_dwell, dwell_per_candidate
from fesapp.control.plant import candidate_plant, lifted
from fesapp.control.reference import minimum_jerk

GRID = {"zeta": [0.5, 1.2], "omega": [3.0, 8.0], "k": [0.2, 0.6], "T": [30, 50]}
N, TS = 60, 0.02


def brute_force_dwell(c, Q, kernel=2.0, limit=500):
    """Iterate the lifted NOILC error map until the error is under half its initial value."""
    G = lifted(candidate_plant(c.zeta, c.omega, c.k, TS), N)
    b = minimum_jerk(kernel, c.T, N)[:, 0]
    e = b - c.k * (G @ b)
    e0 = np.linalg.norm(e)
    step = np.linalg.inv(np.eye(N) + Q * G @ G.T)
    for dwell in range(1, limit):
        if np.linalg.norm(e) < 0.5 * e0:
            return dwell
        e = step @ e
    raise AssertionError("did not halve")


@pytest.mark.parametrize("Q", [0.05, 0.5, 10.0])
def test_dwell_matches_iterating_the_lifted_error_map(Q):
    bank = CandidateBank.from_grid(GRID)
    d = dwell_per_candidate(bank, N, TS, Q, 2.0)
    expected = np.array([brute_force_dwell(c, Q) for c in bank.candidates])
    np.testing.assert_array_equal(d, expected)
    assert auto_dwell(bank, N, TS, Q, 2.0) == expected.max()
    assert expected.max() >= 2  # trial 1 is voluntary only: one NOILC trial at least


def test_weaker_learning_needs_a_longer_dwell():
    bank = CandidateBank.from_grid(GRID)
    assert auto_dwell(bank, N, TS, 0.05, 2.0) > auto_dwell(bank, N, TS, 10.0, 2.0)


def test_dwell_is_independent_of_the_kernel_size_and_channel_count():
    bank = CandidateBank.from_grid(GRID)
    one = dwell_per_candidate(bank, N, TS, 0.5, 2.0)
    np.testing.assert_array_equal(one, dwell_per_candidate(bank, N, TS, 0.5, 0.3))
    np.testing.assert_array_equal(one, dwell_per_candidate(bank, N, TS, 0.5, [2.0, -1.0]))


def test_bad_arguments_are_rejected():
    bank = CandidateBank.from_grid(GRID)
    with pytest.raises(ValueError, match="Q must be positive"):
        auto_dwell(bank, N, TS, 0.0, 2.0)
    with pytest.raises(ValueError, match="N must be"):
        auto_dwell(bank, 1, TS, 1.0, 2.0)
    with pytest.raises(ValueError, match="does not halve"):
        dwell_per_candidate(bank, N, TS, 1e-4, 2.0, max_dwell=3)
