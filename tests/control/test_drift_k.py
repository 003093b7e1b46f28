"""Step 10 in a drift (fesapp.control.clinical.drift): the k shown from the anchor (the first
trial of a segment, fitted alone) carried over by the drift measured between anchors and
updated by the newest trial, with the posterior's standard error (issue 24: `drift` and
`delay_40_drift` showed k 0.00 or 0.11-0.26 for 0.3-0.42 with a small standard error)."""

import json
from pathlib import Path

import numpy as np
import pytest

from fesapp.control.clinical.config import clinical_options
from fesapp.control.clinical.drift import (
    Anchor,
    drift_prior,
    drift_rate,
    posterior_k_se,
    prior_root,
)
from fesapp.control.config import CLINICAL_MODE, with_options
from fesapp.control.plant import CandidateParams, candidate_plant
from fesapp.control.plant import simulate as plant_simulate
from fesapp.control.reference import minimum_jerk
from fesapp.control.refine import FitBounds, GaussianPrior, TrialWindow, fit
from fesapp.control.scenario import load_scenario, simulate
from fesapp.control.suite import late_figures

FLOOR = np.array([0.005, 0.005, 0.005, 1.0, 0.005])
SUITE = Path(__file__).resolve().parents[2] / "fesapp" / "scenarios" / "suite"


def _anchor(trial, params, information=None):
    p = len(params)
    return Anchor(
        trial, np.array(params, float), np.zeros((p, p)) if information is None else information
    )


def test_the_drift_is_the_change_between_anchors_per_trial():
    a = _anchor(10, [1.0, 5.0, 0.50, 300, 1.0])
    b = _anchor(12, [0.96, 5.3, 0.47, 289, 1.0])
    rate = drift_rate(a, b, 5, FLOOR)
    np.testing.assert_allclose(rate, [0.02, 0.15, 0.015, 5.5, 0.005])  # g: at its floor


def test_anchors_far_apart_or_none_before_are_no_drift():
    b = _anchor(12, [0.96, 5.3, 0.47, 289, 1.0])
    assert drift_rate(None, b, 5, FLOOR) is None
    assert drift_rate(_anchor(6, [1.0, 5.0, 0.5, 300, 1.0]), b, 5, FLOOR) is None
    assert drift_rate(_anchor(12, [1.0, 5.0, 0.5, 300, 1.0]), b, 5, FLOOR) is None


def test_the_prior_is_the_anchor_covariance_plus_the_drift_since():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(5, 5))
    A = M @ M.T + 0.1 * np.eye(5)
    rate = np.array([0.02, 0.1, 0.01, 4.0, 0.005])
    info = drift_prior(_anchor(0, np.zeros(5), A), rate, 3)
    np.testing.assert_allclose(
        np.linalg.inv(info), np.linalg.inv(A) + np.diag((3 * rate) ** 2), rtol=1e-8
    )


def test_an_anchor_that_does_not_determine_a_parameter_leaves_only_the_drift_on_it():
    A = np.diag([1e6, 1e6, 0.0, 1e6, 1e6])  # k undetermined by the anchor trial
    rate = np.array([0.02, 0.1, 0.01, 4.0, 0.005])
    info = drift_prior(_anchor(0, np.zeros(5), A), rate, 2)
    assert info[2, 2] == pytest.approx(0.0, abs=1e-12)
    assert info[0, 0] == pytest.approx(1 / (1e-6 + (2 * 0.02) ** 2), rel=1e-9)


def test_the_prior_root_gives_the_prior_in_the_output_units():
    rng = np.random.default_rng(4)
    M = rng.normal(size=(5, 5))
    info = M @ M.T
    R = prior_root(info, 0.005)
    np.testing.assert_allclose(R.T @ R, 0.005**2 * info, rtol=1e-9, atol=1e-15)


def test_the_posterior_error_of_k_holds_data_and_prior():
    F = np.diag([4.0, 4.0, 1.0, 4.0, 4.0])
    prior = np.diag([0, 0, 3.0, 0, 0.0])
    # k: data information 1 / sigma^2 = 1 / 0.25 = 4, prior 3: variance 1 / 7
    assert posterior_k_se(F, 0.25, prior) == pytest.approx(np.sqrt(1 / 7))
    assert posterior_k_se(np.diag([4.0, 4.0, 0.0, 4.0, 4.0]), 0.25, np.zeros((5, 5))) == np.inf


def test_a_gaussian_prior_on_all_parameters_holds_a_fit_that_the_data_do_not_determine():
    N, Ts, kernel = 200, 0.01, np.array([2.0])
    p = CandidateParams(0.9, 6.0, 0.4, 120)
    plant = candidate_plant(p.zeta, p.omega, p.k, Ts)
    y = plant_simulate(plant, p.k * minimum_jerk(2.0, p.T, N))  # no input: k, T trade off
    window = TrialWindow([np.zeros((N, 1))], [y])
    bounds = FitBounds.around([0.6, 4, 0.2, 100], [1.2, 8, 0.6, 140], N)
    mean = np.array([0.9, 6.0, 0.4, 120.0])
    far = np.array([1.1, 7.0, 0.55, 135.0])
    strong = GaussianPrior(mean, 10.0 * np.eye(4) / np.array([0.1, 1.0, 0.1, 10.0]))
    held = fit([far], window, kernel, Ts, bounds, prior=strong)
    np.testing.assert_allclose(held.params, mean, rtol=0.01)
    none = fit([far], window, kernel, Ts, bounds)
    zero = fit([far], window, kernel, Ts, bounds, prior=GaussianPrior(mean, np.zeros((4, 4))))
    np.testing.assert_array_equal(none.params, zero.params)


@pytest.mark.parametrize("case", ["drift", "delay_40_drift"])
def test_in_a_drift_the_k_shown_is_near_and_its_error_covers_the_truth(case):
    scenario = load_scenario(json.loads((SUITE / f"{case}.json").read_text()))
    options = {**CLINICAL_MODE, **clinical_options(scenario.config.Ts)}
    f = late_figures(simulate(scenario, with_options(scenario.config, **options)))
    assert f["k_near_share"] >= 0.9
    assert f["k_cover_share"] >= 0.9
