"""The clinical mode: closed-form discretisation, the local fit, change detection, hysteresis,
and its behaviour on patients the grid does not contain (small trials, for speed)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fesapp.control.bank import CandidateBank
from fesapp.control.config import (
    CLINICAL_MODE,
    PAPER_MODE,
    EngineConfig,
    engine_config,
    with_options,
)
from fesapp.control.engine import EmmilcEngine
from fesapp.control.noilc import check_observer
from fesapp.control.patient import PatientPhase
from fesapp.control.plant import CandidateParams, candidate_plant, continuous_matrices, zoh
from fesapp.control.plant import simulate as plant_simulate
from fesapp.control.reference import minimum_jerk
from fesapp.control.refine import FitBounds, TrialWindow, fit, predict, zoh2
from fesapp.control.scenario import Noise, Scenario, simulate

GRID = {"zeta": [0.6, 1.2], "omega": [4.0, 8.0], "k": [0.2, 0.6], "T": [100, 140]}
N, TS = 200, 0.01


def scenario(phases, trials=20, noise=None):
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0)
    sched = tuple(PatientPhase(t, CandidateParams(*p)) for t, p in phases)
    return Scenario("t", config, GRID, sched, trials, noise or Noise())


def run(sc, mode):
    return simulate(sc, with_options(sc.config, **mode))


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.05, 3.0), st.floats(0.3, 40.0), st.floats(0.0, 2.0), st.sampled_from([0.001, 0.01])
)
def test_closed_form_zoh_equals_the_matrix_exponential(zeta, omega, k, Ts):
    A, B = zoh2(zeta, omega, k, Ts)
    A_e, B_e = zoh(*continuous_matrices(zeta, omega, k)[:2], Ts)  # scipy's expm
    np.testing.assert_allclose(A, A_e, atol=1e-12, rtol=1e-9)
    np.testing.assert_allclose(B, B_e[:, 0], atol=1e-12, rtol=1e-9)
    p = candidate_plant(zeta, omega, k, Ts)
    assert np.array_equal(p.A, A) and np.array_equal(p.B[:, 0], B)


def test_prediction_is_the_candidate_plant_on_voluntary_plus_fes():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(N, 1))
    params = (0.9, 6.0, 0.4, 120)
    win = TrialWindow([u], [np.zeros((N, 1))])
    got = predict(np.array(params, dtype=float), win, np.array([2.0]), TS)[0]
    plant = candidate_plant(*params[:3], TS)
    want = plant_simulate(plant, params[2] * minimum_jerk(2.0, params[3], N) + u)
    np.testing.assert_allclose(got, want, atol=1e-10)


def test_fit_recovers_a_patient_between_grid_points():
    truth = CandidateParams(0.85, 6.5, 0.42, 123)
    rng = np.random.default_rng(3)
    plant = candidate_plant(truth.zeta, truth.omega, truth.k, TS)
    us = [np.zeros((N, 1)), rng.normal(0, 0.5, size=(N, 1))]
    ys = [plant_simulate(plant, truth.k * minimum_jerk(2.0, truth.T, N) + u) for u in us]
    bounds = FitBounds.around([0.6, 4, 0.2, 100], [1.2, 8, 0.6, 140], N)
    res = fit([np.array([1.2, 8.0, 0.6, 140.0])], TrialWindow(us, ys), np.array([2.0]), TS, bounds)
    z, w, k, T = res.params
    assert abs(z - 0.85) < 1e-3 and abs(w - 6.5) < 1e-3 and abs(k - 0.42) < 1e-3 and T == 123


def test_paper_mode_has_no_estimate_and_keeps_the_paper_defaults():
    c = EngineConfig()
    assert c.mode == "paper" and c.clinical is None
    sc = scenario([(1, (0.85, 6.5, 0.42, 123))], trials=3)
    recs = run(sc, PAPER_MODE)
    assert all(r.update.estimate is None and r.update.k_estimate is None for r in recs)
    assert "k_estimate" not in recs[-1].summary()


def test_clinical_mode_settles_and_knows_k_between_grid_points():
    sc = scenario([(1, (0.85, 6.5, 0.42, 123))])
    clinical, paper = run(sc, CLINICAL_MODE), run(sc, PAPER_MODE)
    assert sum(r.update.switched for r in clinical[-10:]) <= 1
    assert abs(clinical[-1].update.k_estimate - 0.42) < 0.02
    assert clinical[-1].summary()["true"] == {"zeta": 0.85, "omega": 6.5, "k": 0.42, "T": 123}
    # the refined T removes the reference's duration mismatch that the bank cannot
    assert clinical[-1].error_intent < 0.5 * paper[-1].error_intent
    assert not any(r.update.clinical.change_detected for r in clinical)
    assert max(r.error_intent for r in clinical[1:]) <= clinical[0].error_intent


def test_a_change_of_the_patient_is_detected_and_followed():
    sc = scenario([(1, (1.0, 5.0, 0.5, 130)), (9, (0.7, 8.0, 0.3, 105))], trials=18)
    recs = run(sc, CLINICAL_MODE)
    detected = [r.trial for r in recs if r.update.clinical.change_detected]
    assert detected == [9]
    assert abs(recs[-1].update.k_estimate - 0.3) < 0.02
    assert recs[-1].update.estimate.T == 105


def test_noise_makes_error_intent_and_measured_differ():
    sc = scenario([(1, (0.85, 6.5, 0.42, 123))], trials=4, noise=Noise(0.03, 1))
    recs = run(sc, CLINICAL_MODE)
    s = recs[-1].summary()
    assert s["error_intent"] != s["error_intent_measured"]
    # the noise adds about 0.03 * sqrt(N) to the measured error, not to the arm's movement
    assert s["error_intent_measured"] > s["error_intent"]
    again = run(sc, CLINICAL_MODE)
    assert again[-1].summary() == s  # the seed makes it reproducible


@pytest.mark.parametrize(
    "bad",
    [
        dict(hysteresis=1.0),
        dict(hysteresis=float("nan")),
        dict(window=0),
        dict(change_ratio=1.0),
        dict(change_ratio=float("inf")),
        dict(observer_gain=(float("nan"), 1.0)),
    ],
)
def test_bad_clinical_options_are_refused(bad):
    with pytest.raises(ValueError):
        engine_config("clinical", **bad)


def test_an_unstable_observer_is_refused():
    bank = CandidateBank.from_grid(GRID)
    with pytest.raises(ValueError, match="unstable"):
        EmmilcEngine(bank, engine_config(N=N, Ts=TS, observer_gain=(1e9, 1e9)))
    plants = [candidate_plant(*d, TS) for d in bank.dynamics]
    check_observer(plants, np.array([[-0.5], [-5.0]]))  # a damping gain is accepted
