import json

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from fesapp.control.bank import GridError, candidates_from_json
from fesapp.control.candidate_gap import (
    MetricSetup,
    candidate_distance,
    dynamics_distance,
    features,
    lifted_augmented_gap,
    paired_dynamics_distance,
    voluntary_distance,
    zoh_batch,
)
from fesapp.control.cover import Box, CandidateIndex, cover_radius, nearest, params_of
from fesapp.control.design import design_cover, greedy_cover, uniform_grid
from fesapp.control.gap import gap_metric, nu_gap
from fesapp.control.plant import CandidateParams, candidate_plant, lifted
from fesapp.control.reference import minimum_jerk

RNG = np.random.default_rng(7)
PLANTS = np.column_stack(
    [
        RNG.uniform(0.4, 1.6, 8),
        RNG.uniform(2, 11, 8),
        RNG.uniform(0.0, 0.8, 8),
        RNG.uniform(20, 60, 8),
    ]
)
SMALL = MetricSetup(N=60, Ts=0.02)


def test_closed_form_zoh_matches_the_matrix_exponential():
    A, B = zoh_batch(PLANTS, 0.01)
    for i, (z, w, k, _) in enumerate(PLANTS):
        p = candidate_plant(z, w, k, 0.01)
        np.testing.assert_allclose(A[i], p.A, atol=1e-13)
        np.testing.assert_allclose(B[i], p.B[:, 0], atol=1e-13)


def test_voluntary_line_is_the_lifted_g_h_r():
    f = features(PLANTS, SMALL)
    for i, (z, w, k, T) in enumerate(PLANTS):
        G = lifted(candidate_plant(z, w, k, SMALL.Ts), SMALL.N)
        v = G @ (k * minimum_jerk(1.0, T, SMALL.N)[:, 0])
        line = np.concatenate([[1.0], v]) / np.linalg.norm(np.concatenate([[1.0], v]))
        np.testing.assert_allclose(f.line[i], line, atol=1e-12)


def test_grid_nu_gap_is_a_close_lower_bound_of_the_exact_nu_gap():
    setup = MetricSetup()
    f = features(PLANTS, setup)
    D = dynamics_distance(f, f, setup.Ts)
    for j in range(1, len(PLANTS)):
        exact = nu_gap(tuple(f.tf[0]), tuple(f.tf[j]), dt=setup.Ts)
        assert D[0, j] <= exact + 1e-9
        assert D[0, j] == pytest.approx(exact, abs=2e-3)
    np.testing.assert_allclose(D, D.T, atol=1e-12)
    assert np.all(np.abs(np.diag(D)) < 1e-6)
    ia, ib = np.array([[0, 1], [2, 3]]), np.array([[4, 5], [6, 7]])
    np.testing.assert_allclose(
        paired_dynamics_distance(f, ia, f, ib, setup.Ts), D[ia, ib], atol=1e-12
    )


def test_t_only_enters_the_voluntary_part():
    a, b = [1.0, 5.0, 0.5, 40.0], [1.0, 5.0, 0.5, 50.0]
    f = features(np.array([a, b]), SMALL)
    assert dynamics_distance(f, f, SMALL.Ts)[0, 1] < 1e-7
    vol = voluntary_distance(f, f)[0, 1]
    assert vol > 1e-3
    assert candidate_distance(a, b, SMALL) == pytest.approx(vol, abs=1e-9)
    assert candidate_distance(a, a, SMALL) == pytest.approx(0.0, abs=1e-6)
    assert candidate_distance(PLANTS[0], PLANTS[1], SMALL) == pytest.approx(
        candidate_distance(PLANTS[1], PLANTS[0], SMALL), abs=1e-9
    )


def _graph_basis(op: np.ndarray) -> np.ndarray:
    return np.concatenate([np.eye(op.shape[1]), op], axis=0)


@pytest.mark.parametrize("j", [1, 2, 3])
def test_stated_bound_against_the_exact_lifted_augmented_gap(j):
    N, Ts = 40, 0.05
    p1, p2 = PLANTS[0], PLANTS[j]
    lhs = lifted_augmented_gap(p1, p2, N, Ts)
    Gs, vs = [], []
    for z, w, k, T in (p1, p2):
        G = lifted(candidate_plant(z, w, k, Ts), N)
        Gs.append(G)
        vs.append(G @ (k * minimum_jerk(1.0, T, N)[:, 0]))
    delta_n = np.sin(np.max(subspace_angles(_graph_basis(Gs[0]), _graph_basis(Gs[1]))))
    f = features(np.array([p1, p2]), MetricSetup(N=N, Ts=Ts))
    delta_v = voluntary_distance(f, f)[0, 1]
    cos = []
    for G, v in zip(Gs, vs, strict=True):
        gamma = np.concatenate([np.eye(N), np.zeros((1, N)), G])  # {(u, 0, G u)}
        e = np.concatenate([np.zeros(N), [1.0], v])[:, None]
        cos.append(np.cos(np.min(subspace_angles(gamma, e))))
    kappa = np.sqrt(2.0 / (1.0 - max(cos)))
    assert lhs <= kappa * max(delta_n, delta_v) + 1e-9
    # The finite-horizon gap of G stays below the LTI gap the cheap distance uses.
    assert delta_n <= gap_metric(tuple(f.tf[0]), tuple(f.tf[1]), dt=Ts) + 1e-9


def test_pruned_nearest_equals_the_full_search():
    setup = MetricSetup(N=80, Ts=0.01)
    cands = params_of(
        [
            CandidateParams(z, w, k, T)
            for z in (0.5, 1.2)
            for w in (3, 8)
            for k in (0.2, 0.6)
            for T in (40, 70)
        ]
    )
    index = CandidateIndex(cands, setup)
    pf = features(Box((0.4, 2, 0.1, 30), (1.6, 11, 0.8, 80)).sample(64, 3), setup)
    d1, _ = nearest(pf, index, prune=True)
    d2, _ = nearest(pf, index, prune=False)
    np.testing.assert_allclose(d1, d2, atol=1e-12)


def test_cover_radius_of_a_point_box_at_a_candidate_is_zero():
    c = [CandidateParams(1.0, 5.0, 0.5, 40), CandidateParams(0.7, 8.0, 0.3, 30)]
    rep = cover_radius(c, Box((1.0, 5.0, 0.5, 40), (1.0, 5.0, 0.5, 40)), SMALL, samples=8, starts=1)
    assert rep.radius_exact == pytest.approx(0.0, abs=1e-6)
    assert rep.nearest == c[0]


def test_cover_radius_finds_a_plant_at_least_as_far_as_the_samples():
    c = [CandidateParams(1.0, 3.0, 0.5, 40), CandidateParams(1.0, 9.0, 0.5, 40)]
    box = Box((1.0, 3.0, 0.5, 40), (1.0, 9.0, 0.5, 40))
    rep = cover_radius(c, box, SMALL, samples=16, starts=2)
    # omega = 5.2 lies between the two candidates; the radius is at least its distance.
    mid = min(candidate_distance([1.0, 5.2, 0.5, 40], p, SMALL) for p in params_of(c))
    assert rep.radius_exact >= mid - 1e-3
    assert 3.0 <= rep.worst_plant[1] <= 9.0
    assert rep.radius_exact <= 1.0


def test_box_validation():
    with pytest.raises(ValueError, match="low <= high"):
        Box((1.0, 5.0, 0.5, 40), (0.5, 5.0, 0.5, 40))
    with pytest.raises(ValueError, match="plant family"):
        Box((0.0, 5.0, 0.5, 40), (1.0, 5.0, 0.5, 40))
    with pytest.raises(ValueError, match="lacks"):
        Box.from_ranges({"zeta": (1, 2)})


def test_greedy_cover_picks_the_largest_sets():
    cover = np.array([[1, 1, 1, 0, 0], [0, 0, 0, 1, 1], [1, 0, 0, 1, 0], [0, 0, 1, 0, 1]], bool)
    assert sorted(greedy_cover(cover)) == [0, 1]
    with pytest.raises(ValueError, match="covered by no"):
        greedy_cover(np.zeros((2, 2), bool))


def test_uniform_grid_is_cell_centred():
    grid = uniform_grid(Box((0.4, 2.0, 0.1, 200), (1.6, 11.0, 0.1, 400)), (2, 3, 1, 2))
    assert len(grid) == 12
    assert sorted({c.zeta for c in grid}) == pytest.approx([0.7, 1.3])
    assert sorted({c.omega for c in grid}) == pytest.approx([3.5, 6.5, 9.5])
    assert {c.k for c in grid} == {0.1}
    assert sorted({c.T for c in grid}) == [250, 350]


def test_design_covers_a_small_box_with_fewer_candidates_than_a_uniform_grid():
    box = Box((0.8, 4.0, 0.3, 40), (1.2, 6.0, 0.5, 50))
    res = design_cover(box, 0.12, SMALL, samples=64, check_samples=64, starts=2)
    assert res.check.radius_exact <= 0.12
    assert all(isinstance(c.T, int) for c in res.candidates)
    assert len(res.candidates) < 2**4  # two points per axis would be the first uniform try


def test_candidates_from_json_accepts_grid_scenario_and_list():
    grid = {"zeta": [1.0], "omega": [5, 8], "k": [0.5], "T": [300]}
    listed = [{"zeta": 1.0, "omega": 5.0, "k": 0.5, "T": 300}]
    for data, n in ((grid, 2), ({"N": 400, "grid": grid}, 2), (listed, 1)):
        assert len(candidates_from_json(json.loads(json.dumps(data)))) == n
    with pytest.raises(GridError, match="exactly the keys"):
        candidates_from_json([{"zeta": 1.0}])
    with pytest.raises(GridError, match="twice"):
        candidates_from_json(listed * 2)
