"""The stimulation's effectiveness g (clinical mode, fesapp.control.refine): `y = G_k (k B r~ +
g u)`. No stimulation map is exact and FES fatigue lowers g; in a model without it only
k -> infinity absorbs a g != 1 at steady state, so the k shown to the therapist ran to the fit's
bound on every rig."""

import numpy as np
import pytest

from fesapp.control.clinical import ClinicalConfig
from fesapp.control.config import CLINICAL_MODE, engine_config, with_options
from fesapp.control.patient import PatientPhase, SimulatedPatient, parse_schedule
from fesapp.control.plant import CandidateParams, candidate_plant
from fesapp.control.plant import simulate as plant_simulate
from fesapp.control.reference import minimum_jerk
from fesapp.control.refine import (
    FitBounds,
    Prior,
    TrialWindow,
    fit,
    k_standard_errors,
    predict,
)
from fesapp.control.scenario import Scenario, simulate

N, TS = 200, 0.01
KERNEL = np.array([2.0])
GRID = {"zeta": [0.6, 0.9, 1.2], "omega": [4, 6, 8], "k": [0.2, 0.4, 0.6], "T": [100, 120, 140]}
BOUNDS = FitBounds.around([0.6, 4, 0.2, 100], [1.2, 8, 0.6, 140], N).with_gain(0.3, 3.0)


def output(p: CandidateParams, g: float, u: np.ndarray) -> np.ndarray:
    plant = candidate_plant(p.zeta, p.omega, p.k, TS)
    return plant_simulate(plant, p.k * minimum_jerk(2.0, p.T, N) + g * u)


def test_a_five_vector_with_g_1_predicts_as_the_four_vector_and_g_scales_the_fes_part():
    rng = np.random.default_rng(1)
    u = rng.normal(0, 0.5, (N, 1))
    win = TrialWindow([u, np.zeros((N, 1))], [u, u])
    x4 = np.array([0.9, 6.0, 0.4, 120.0])
    y1 = predict(np.append(x4, 1.0), win, KERNEL, TS)
    assert np.allclose(y1, predict(x4, win, KERNEL, TS), atol=1e-14)
    vol = predict(x4, TrialWindow([np.zeros((N, 1))], [u]), KERNEL, TS)[0]
    y2 = predict(np.append(x4, 0.7), win, KERNEL, TS)
    assert np.allclose(y2[0] - vol, 0.7 * (y1[0] - vol), atol=1e-12)
    assert np.allclose(y2[1], vol, atol=1e-14)  # no stimulation: g does not matter
    p = CandidateParams(0.9, 6.0, 0.4, 120)
    assert np.allclose(y2[0], output(p, 0.7, u), atol=1e-10)  # and it is the plant's response


def test_the_fit_recovers_g_and_k_from_a_voluntary_and_two_stimulated_trials():
    p, g = CandidateParams(0.8, 5.5, 0.35, 115), 0.8
    rng = np.random.default_rng(2)
    us = [np.zeros((N, 1))] + [np.abs(rng.normal(0.8, 0.3, (N, 1))) for _ in range(2)]
    win = TrialWindow(us, [output(p, g, u) for u in us])
    start = np.array([0.9, 6.0, 0.4, 120.0, 1.0])
    x = fit([start], win, KERNEL, TS, BOUNDS).params
    assert x[2] == pytest.approx(0.35, abs=0.01) and x[4] == pytest.approx(0.8, abs=0.01)
    # the model without g cannot explain the same trials
    four = fit([start[:4]], win, KERNEL, TS, FitBounds(BOUNDS.lo[:4], BOUNDS.hi[:4]))
    assert four.cost > 100 * fit([start], win, KERNEL, TS, BOUNDS).cost + 1e-6


def test_g_without_any_stimulation_is_left_out_of_the_standard_error_of_k():
    # trial 0 is voluntary only: g has no information, and leaving it out is exact
    p = CandidateParams(0.9, 6.0, 0.4, 120)
    u = np.zeros((N, 1))
    win = TrialWindow([u], [output(p, 1.0, u) + 0.01 * np.sin(np.arange(N))[:, None]])
    x4 = np.array([0.9, 6.0, 0.4, 120.0])
    se4 = k_standard_errors(x4, win, KERNEL, TS, ClinicalConfig().noise_floor)
    se5 = k_standard_errors(np.append(x4, 1.0), win, KERNEL, TS, ClinicalConfig().noise_floor)
    assert np.isfinite(se5[0]) and se5[0] == pytest.approx(se4[0], rel=0.02)


def _measured_se(record):
    """The standard error of the k shown at its measurement (inf: not measured)."""
    c = record.update.clinical
    if c.k_measured_trial is None:
        return float("inf")
    age = record.trial - c.k_measured_trial
    return float(np.sqrt(max(c.k_se**2 - age * ClinicalConfig().k_walk**2, 0.0)))


def _clinical(phases, trials=25, **options):
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0)
    sched = tuple(PatientPhase(t, CandidateParams(*p), g) for t, p, g in phases)
    sc = Scenario("g", config, GRID, sched, trials)
    return simulate(sc, with_options(config, **{**CLINICAL_MODE, **options}))


@pytest.mark.parametrize("g", [0.75, 1.3])
def test_clinical_mode_shows_the_right_k_when_the_stimulation_map_is_off(g):
    phases = [(1, (0.9, 6.0, 0.4, 120), g)]
    with_g = _clinical(phases)
    last = with_g[-1].summary()
    # certain at its measurement (the error shown also holds the walk since: k_shown.aged)
    assert last["k_estimate"] == pytest.approx(0.4, abs=0.05)
    assert _measured_se(with_g[-1]) <= ClinicalConfig().k_se_max
    assert last["g_estimate"] == pytest.approx(g, rel=0.03)
    assert last["true_g"] == g
    # without g the k shown is wrong or the trials do not determine it: the old model
    without = _clinical(phases, fit_gain=False)[-1]
    s = without.summary()
    unmeasured = not _measured_se(without) <= ClinicalConfig().k_se_max
    assert unmeasured or abs(s["k_estimate"] - 0.4) > 0.1
    assert "g_estimate" not in s


def test_fes_fatigue_lowers_g_and_the_fit_follows_it_while_k_stays():
    phases = [(1, (0.9, 6.0, 0.4, 120), 1.0)] + [
        (6 + i, (0.9, 6.0, 0.4, 120), round(1.0 - 0.025 * i, 3)) for i in range(1, 13)
    ]
    records = _clinical(phases, trials=30)
    last = records[-1].summary()
    assert last["g_estimate"] == pytest.approx(0.7, abs=0.03)
    assert last["k_estimate"] == pytest.approx(0.4, abs=0.05)


def test_g_is_read_from_a_scenario_schedule_and_checked():
    phase = {"from_trial": 1, "zeta": 1, "omega": 5, "k": 0.5, "T": 100}
    assert parse_schedule([{**phase, "g": 0.9}])[0].gain == 0.9
    assert parse_schedule([phase])[0].gain == 1.0
    for bad in (0.0, -1, float("nan"), "x"):
        with pytest.raises(ValueError, match="phase 1"):
            parse_schedule([{**phase, "g": bad}])


def test_the_simulated_patient_applies_g_to_the_stimulation_only():
    p = CandidateParams(0.9, 6.0, 0.4, 120)
    u = np.full((N, 1), 0.5)
    one = SimulatedPatient([PatientPhase(1, p, 1.0)], N, TS, [2.0])
    half = SimulatedPatient([PatientPhase(1, p, 0.5)], N, TS, [2.0])
    assert np.allclose(half.run_trial(1, u)[0], one.run_trial(1, 0.5 * u)[0], atol=1e-12)
    # sample by sample (the rig's path) gives the same
    half.begin_trial(1)
    ys = [half.output()] + [half.step(u[t]) for t in range(N - 1)]
    assert np.allclose(np.array(ys), half.run_trial(1, u)[0], atol=1e-12)


def test_fit_gain_needs_the_continuous_fit():
    with pytest.raises(ValueError, match="fit_gain"):
        engine_config("clinical", refine=False, check_after=None, drift_score=None, fit_gain=True)


def test_a_prior_holds_g_where_the_data_say_little_and_yields_where_they_say_much():
    p, g = CandidateParams(0.9, 6.0, 0.4, 120), 0.8
    rng = np.random.default_rng(4)
    start = np.array([0.9, 6.0, 0.4, 120.0, 1.0])

    def fitted_g(amplitude: float) -> float:
        us = [np.zeros((N, 1)), amplitude * np.abs(rng.normal(1.0, 0.3, (N, 1)))]
        win = TrialWindow(us, [output(p, g, u) + 0.02 * rng.normal(size=(N, 1)) for u in us])
        prior = Prior(4, 1.0, 0.02 / 0.02)  # noise 0.02 rad, g within about 0.02 of 1
        return float(fit([start], win, KERNEL, TS, BOUNDS, prior=prior).params[4])

    assert fitted_g(0.002) == pytest.approx(1.0, abs=0.03)  # a trace of stimulation: the prior
    assert fitted_g(1.0) == pytest.approx(0.8, abs=0.01)  # a real trial: the data
