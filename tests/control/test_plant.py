import numpy as np
import pytest

from fesapp.control.bank import CandidateBank, GridError, grid_candidates
from fesapp.control.plant import CandidateParams, candidate_plant, lifted, simulate
from fesapp.control.reference import minimum_jerk


def test_zoh_matches_fine_euler_integration():
    plant = candidate_plant(1.0, 5.0, 0.5, Ts=0.01)
    # Classical RK4 of the continuous system with u = 1 held over each sample.
    z, w, k = 1.0, 5.0, 0.5

    def f(x):
        return np.array([x[1], -w * w * (1 + k) * x[0] - 2 * z * w * x[1] + w * w * 1.0])

    x = np.zeros(2)
    sub = 100
    h = 0.01 / sub
    xs = []
    for _ in range(5):
        xs.append(x.copy())
        for _ in range(sub):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xd = np.zeros(2)
    for t in range(5):
        np.testing.assert_allclose(xd, xs[t], rtol=1e-9, atol=1e-12)
        xd = plant.A @ xd + plant.B[:, 0] * 1.0


def test_dc_gain_is_one_over_one_plus_k():
    plant = candidate_plant(1.3, 8.0, 0.4, Ts=0.01)
    y = simulate(plant, np.ones((3000, 1)))
    assert y[-1, 0] == pytest.approx(1 / 1.4, rel=1e-6)


def test_lifted_equals_simulation_multichannel():
    plant = candidate_plant(0.7, 5.0, 0.3, Ts=0.01, channels=2)
    rng = np.random.default_rng(1)
    u = rng.normal(size=(30, 2))
    G = lifted(plant, 30)
    np.testing.assert_allclose(G @ u.ravel(), simulate(plant, u).ravel(), atol=1e-12)
    assert np.all(G[:2, :] == 0.0)  # y(0) = 0 whatever u: D = 0, x(0) = 0


def test_minimum_jerk_endpoints_and_hold():
    ref = minimum_jerk(2.0, T=300, N=400)
    assert ref.shape == (400, 1)
    assert ref[0, 0] == 0.0 and ref[300, 0] == pytest.approx(2.0) and ref[-1, 0] == 2.0
    assert ref[150, 0] == pytest.approx(1.0)
    assert np.all(np.diff(ref[:, 0]) >= 0)


def test_bank_groups_shared_dynamics():
    bank = CandidateBank.from_grid(
        {"zeta": [0.4, 1.0], "omega": [5], "k": [0.1, 0.2], "T": [200, 300, 400]}
    )
    assert len(bank) == 12 and len(bank.dynamics) == 4 and bank.durations == (200, 300, 400)
    assert bank[int(np.flatnonzero(bank.T_index == 2)[0])].T == 400


@pytest.mark.parametrize(
    "grid, message",
    [
        ({"zeta": [1], "omega": [5], "k": [0.1]}, "lacks T"),
        ({"zeta": [], "omega": [5], "k": [0.1], "T": [3]}, "empty"),
        ({"zeta": [-1], "omega": [5], "k": [0.1], "T": [3]}, "zeta must be"),
        ({"zeta": [1], "omega": [5], "k": [0.1], "T": [2.5]}, "T must be"),
        ({"zeta": [1], "omega": "5", "k": [0.1], "T": [3]}, "list of numbers"),
    ],
)
def test_bad_grid_is_refused_with_reason(grid, message):
    with pytest.raises(GridError, match=message):
        grid_candidates(grid)


def test_candidate_params_validation():
    with pytest.raises(ValueError, match="omega"):
        CandidateParams(1.0, 0.0, 0.1, 10)
