"""The k shown to the therapist: its standard error from the fit's Fisher information, and the
flag that keeps an unidentifiable k from being reported as a precise number (issue 13)."""

import numpy as np

from fesapp.control.clinical import ClinicalConfig
from fesapp.control.config import CLINICAL_MODE, engine_config, with_options
from fesapp.control.patient import PatientPhase
from fesapp.control.plant import CandidateParams, candidate_plant, lifted
from fesapp.control.plant import simulate as plant_simulate
from fesapp.control.reference import minimum_jerk
from fesapp.control.refine import FitBounds, TrialWindow, fit, k_standard_errors, k_without_first
from fesapp.control.scenario import Scenario, simulate

N, TS = 200, 0.01
KERNEL = np.array([2.0])
TRUTH = CandidateParams(0.9, 6.0, 0.5, 120)
BOUNDS = FitBounds.around([0.6, 4, 0.2, 100], [1.2, 8, 0.6, 140], N)


def output(p: CandidateParams, u: np.ndarray) -> np.ndarray:
    plant = candidate_plant(p.zeta, p.omega, p.k, TS)
    return plant_simulate(plant, p.k * minimum_jerk(2.0, p.T, N) + u)


def converged_input(p: CandidateParams) -> np.ndarray:
    """The input with which the patient's arm follows B* r~ exactly: what ILC converges to."""
    r = minimum_jerk(2.0, p.T, N)[:, 0]
    G = lifted(candidate_plant(p.zeta, p.omega, p.k, TS), N)
    v = np.zeros(N)
    v[:-1] = np.linalg.solve(G[1:, :-1], r[1:])  # y(t+1) depends on v(0..t)
    return (v - p.k * r)[:, None]


def test_with_the_converged_input_the_arm_moves_the_same_whatever_k_is():
    # y = G_k (k B r~ + u): with u = u_ss the arm follows B r~ for every k to within a few
    # milliradians (continuous time: exactly), so no estimator can see a change of k alone
    # once the learning has converged.
    u = converged_input(TRUTH)
    r = minimum_jerk(2.0, TRUTH.T, N)
    for k in (0.1, 0.3, 0.8):
        y = output(CandidateParams(TRUTH.zeta, TRUTH.omega, k, TRUTH.T), u)
        assert np.abs(y - r).max() < 0.006  # rad; the voluntary motion alone is 1.3 rad
    y_vol = output(TRUTH, np.zeros((N, 1)))
    assert np.abs(y_vol - r).max() > 0.5


def test_k_is_unidentifiable_from_converged_trials_and_the_error_says_so():
    u = converged_input(TRUTH)
    window = TrialWindow([u, u, u], [output(TRUTH, u)] * 3)
    se = k_standard_errors(np.array([*TRUTH.dynamics, TRUTH.T]), window, KERNEL, TS, 0.005)
    assert np.all(se > 4 * ClinicalConfig().k_se_max)


def test_a_voluntary_trial_determines_k_and_the_error_matches_the_scatter_of_the_fit():
    rng = np.random.default_rng(5)
    noise = 0.03
    us = [np.zeros((N, 1)), rng.normal(0, 0.5, size=(N, 1))]
    clean = [output(TRUTH, u) for u in us]
    ks, ses = [], []
    for _ in range(16):
        ys = [y + rng.normal(0, noise, y.shape) for y in clean]
        win = TrialWindow(us, ys)
        res = fit([np.array([1.0, 5.0, 0.4, 125.0])], win, KERNEL, TS, BOUNDS)
        ks.append(res.params[2])
        ses.append(k_standard_errors(res.params, win, KERNEL, TS, ClinicalConfig().noise_floor)[0])
    se, spread = float(np.mean(ses)), float(np.std(ks, ddof=1))
    assert se < ClinicalConfig().k_se_max
    assert abs(np.mean(ks) - TRUTH.k) < 3 * se
    assert 0.5 < spread / se < 2.0  # the standard error is the fit's real scatter


def test_the_error_of_later_trials_alone_is_larger_than_with_the_informative_first():
    u_ss = converged_input(TRUTH)
    us = [np.zeros((N, 1)), u_ss, u_ss, u_ss]
    win = TrialWindow(us, [output(TRUTH, u) for u in us])
    se = k_standard_errors(np.array([*TRUTH.dynamics, TRUTH.T]), win, KERNEL, TS, 0.005)
    # trial 1 (voluntary) determines k; trials 2-4 do not
    assert se[0] < ClinicalConfig().k_se_max < se[1]


GRID = {"zeta": [0.6, 1.2], "omega": [4.0, 8.0], "k": [0.2, 0.6], "T": [100, 140]}


def _run(phases, trials):
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0)
    sched = tuple(PatientPhase(t, CandidateParams(*p)) for t, p in phases)
    sc = Scenario("t", config, GRID, sched, trials)
    return simulate(sc, with_options(config, **CLINICAL_MODE))


def test_a_k_outside_the_fit_box_is_shown_as_uncertain_not_as_the_bound():
    recs = _run([(1, (0.9, 6.0, 1.6, 120))], trials=4)  # the fit's k box ends at 0.8
    s = recs[-1].summary()
    assert s["k_estimate"] >= 0.79 and s["k_uncertain"] is True


def test_a_patient_inside_the_box_gets_a_precise_k_and_when_it_was_measured():
    recs = _run([(1, (0.9, 6.0, 0.45, 120))], trials=6)
    s = recs[-1].summary()
    assert abs(s["k_estimate"] - 0.45) < 0.02
    assert s["k_uncertain"] is False and 0 < s["k_se"] < ClinicalConfig().k_se_max
    assert 1 <= s["k_measured_trial"] <= 6


def test_dropping_a_stale_first_trial_shows_the_bias_it_put_on_k():
    # A drift leaves the memory's oldest trial from the patient of some trials ago; it carries
    # most of the information about k, so the joint fit's k is pulled towards the old one.
    old = CandidateParams(1.1, 5.5, 0.25, 130)
    rng = np.random.default_rng(2)
    us = [np.zeros((N, 1))] + [rng.normal(0, 0.3, size=(N, 1)) for _ in range(3)]
    ys = [output(old, us[0])] + [output(TRUTH, u) for u in us[1:]]
    win = TrialWindow(us, ys)
    joint = fit([np.array([1.0, 5.0, 0.4, 125.0])], win, KERNEL, TS, BOUNDS)
    shift, se = k_without_first(joint.params, win, KERNEL, TS, ClinicalConfig().noise_floor)
    assert abs(joint.params[2] - TRUTH.k) > 0.05  # biased by the stale trial
    assert abs(joint.params[2] + shift[1] - TRUTH.k) < 0.3 * abs(joint.params[2] - TRUTH.k)
    assert abs(shift[1]) / se[1] > 3 and se[1] < ClinicalConfig().k_se_max


def test_trials_of_one_patient_are_never_stale():
    rng = np.random.default_rng(4)
    us = [np.zeros((N, 1))] + [rng.normal(0, 0.3, size=(N, 1)) for _ in range(3)]
    ys = [output(TRUTH, u) + rng.normal(0, 0.03, (N, 1)) for u in us]
    win = TrialWindow(us, ys)
    joint = fit([np.array([1.0, 5.0, 0.4, 125.0])], win, KERNEL, TS, BOUNDS)
    shift, se = k_without_first(joint.params, win, KERNEL, TS, ClinicalConfig().noise_floor)
    assert np.all(np.abs(shift[1:]) / se[1:] < 3)
