"""The clinical mode's drift test (refine.change_point_scores, clinical.change.drift_split): a slow
drift of the arm's mechanics shows on no single trial, so the change test does not fire; the
memory's old trials then pull the fit towards the patient of some trials ago (issue 13)."""

import numpy as np
import pytest

from fesapp.control.clinical import ClinicalConfig
from fesapp.control.clinical.change import drift_split
from fesapp.control.config import CLINICAL_MODE, engine_config, with_options
from fesapp.control.patient import PatientPhase
from fesapp.control.plant import CandidateParams, candidate_plant
from fesapp.control.plant import simulate as plant_simulate
from fesapp.control.reference import minimum_jerk
from fesapp.control.refine import FitBounds, TrialWindow, change_point_scores, fit, predict
from fesapp.control.scenario import Noise, Scenario, simulate

N, TS = 200, 0.01
KERNEL = np.array([2.0])
BOUNDS = FitBounds.around([0.6, 4, 0.2, 100], [1.2, 8, 0.6, 140], N)
GRID = {"zeta": [0.6, 0.9, 1.2], "omega": [4, 6, 8], "k": [0.2, 0.4, 0.6], "T": [100, 120, 140]}


def output(p: CandidateParams, u: np.ndarray) -> np.ndarray:
    plant = candidate_plant(p.zeta, p.omega, p.k, TS)
    return plant_simulate(plant, p.k * minimum_jerk(2.0, p.T, N) + u)


def _window(patients, rng, noise):
    us = [np.zeros((N, 1))] + [rng.normal(0, 0.3, size=(N, 1)) for _ in patients[1:]]
    ys = [output(p, u) + rng.normal(0, noise, (N, 1)) for p, u in zip(patients, us, strict=True)]
    return TrialWindow(us, ys)


def test_one_patient_scores_like_chi_squared_with_four_degrees_of_freedom():
    rng = np.random.default_rng(11)
    p = CandidateParams(0.9, 6.0, 0.4, 120)
    highest = []
    for _ in range(5):
        win = _window([p] * 8, rng, 0.03)
        x = fit([np.array([1.0, 5.5, 0.35, 118.0])], win, KERNEL, TS, BOUNDS).params
        scores = change_point_scores(x, win, KERNEL, TS, ClinicalConfig().noise_floor)
        assert scores[0] == 0.0
        highest.append(scores.max())
    # chi-squared(4): mean 4; the largest of 7 splits stays well below the test's 25
    assert max(highest) < 25 and np.median(highest) > 1


def test_a_drift_inside_the_window_scores_high_past_its_start():
    rng = np.random.default_rng(12)
    old = [CandidateParams(0.9, 6.0, 0.4, 120)] * 4
    new = [CandidateParams(0.9 - 0.02 * i, 6.0 - 0.15 * i, 0.4, 120 + 2 * i) for i in range(1, 7)]
    win = _window(old + new, rng, 0.03)
    x = fit([np.array([0.9, 6.0, 0.4, 120.0])], win, KERNEL, TS, BOUNDS).params
    scores = change_point_scores(x, win, KERNEL, TS, ClinicalConfig().noise_floor)
    assert scores.max() > 25
    # the best split lies inside the drift: a cut there drops every trial of the old patient
    # (a gradual drift has no single change point; the most different tail scores highest)
    assert int(np.argmax(scores)) >= 4


def _run(phases, trials, noise, seed, **options):
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0)
    sched = tuple(PatientPhase(t, CandidateParams(*p)) for t, p in phases)
    sc = Scenario("t", config, GRID, sched, trials, Noise(noise, seed))
    return simulate(sc, with_options(config, **{**CLINICAL_MODE, **options}))


@pytest.mark.slow  # 12 simulations of 35 trials: six noise realisations, with and without
def test_the_drift_test_keeps_the_fit_on_a_slowly_drifting_arm():
    # zeta, omega and T drift over trials 8-19, in steps that no single trial's change test
    # sees through 0.03-0.04 rad of sensor noise; six noise realisations (with three, one
    # realisation whose fit lands in another local minimum decided the test).
    start, end = (1.1, 7.0, 0.4, 110), (0.7, 4.5, 0.4, 135)
    phases = [(1, start)] + [
        (7 + i, tuple(a + (b - a) * i / 12 for a, b in zip(start, end, strict=True)))
        for i in range(1, 13)
    ]
    phases = [(t, (z, w, k, round(T))) for t, (z, w, k, T) in phases]
    e_with, e_without = [], []
    for noise, seed in ((0.03, 1), (0.04, 2), (0.04, 3), (0.03, 4), (0.04, 5), (0.03, 6)):
        with_test = _run(phases, 35, noise, seed)
        without = _run(phases, 35, noise, seed, drift_score=None)
        e_with.append(np.mean([r.error_intent for r in with_test[7:]]))
        e_without.append(np.mean([r.error_intent for r in without[7:]]))
    # measured: 0.92 against 1.05 rad (0.77 against 0.88 before g was fitted: see docs/control.md)
    assert np.mean(e_with) < 0.9 * np.mean(e_without)


def _converged_window(rng, bump: float, spread: float):
    """Eight trials of one patient around the input that tracks B r~ (u* = F^-1 B r~, what the
    learning converges to), perturbed by `spread`; the last four carry the same smooth extra
    motion of `bump` rad that the model cannot explain (a rig's mismatch repeats)."""
    from scipy.signal import lfilter

    from fesapp.control.refine import transfer

    p = np.array([0.9, 6.0, 0.4, 120.0])
    num, den = transfer(*p[:3], TS)
    r = minimum_jerk(2.0, 120, N)
    # u* solves G (k B r~ + u) = B r~: least squares on the lifted response of G
    G = np.array([lfilter(num, den, np.eye(N)[i]) for i in range(N)]).T
    target = (r - lfilter(num, den, 0.4 * r[:, 0])[:, None])[:, 0]
    u_star = np.linalg.lstsq(G, target, rcond=None)[0]
    us, ys = [], []
    pattern = bump * np.sin(np.pi * np.arange(N) / N)[:, None] ** 2
    for b in range(8):
        u = u_star[:, None] + spread * rng.normal(size=(N, 1))
        y = predict(p, TrialWindow([u], [u]), KERNEL, TS)[0]
        ys.append(y + (pattern if b >= 4 else 0.0) + 0.002 * rng.normal(size=(N, 1)))
        us.append(u)
    return p, TrialWindow(us, ys)


def test_on_a_rig_no_drift_cut_leaves_trials_which_do_not_determine_k():
    c = ClinicalConfig()

    def split(x, win, guard):
        return drift_split(
            x, win, KERNEL, TS, c.noise_floor, c.drift_score, c.drift_keep, guard, c.k_se_max
        )

    rng = np.random.default_rng(5)
    x, win = _converged_window(rng, bump=0.01, spread=0.002)
    x = np.append(x, 1.0) if c.fit_gain else x
    scores = change_point_scores(x, win, KERNEL, TS, c.noise_floor)
    assert scores.max() > 25  # the score test alone would cut
    assert split(x, win, guard=True) == 0
    assert split(x, win, guard=False) >= 1  # simulation's
    # the same mismatch where the trials after the split do determine k: the cut is made
    x, win = _converged_window(rng, bump=0.01, spread=0.3)
    x = np.append(x, 1.0) if c.fit_gain else x
    assert split(x, win, guard=True) >= 1
