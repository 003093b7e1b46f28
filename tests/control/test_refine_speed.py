"""The clinical update's fast paths (issue 25) compute what the direct definitions compute:
the fit's cached filtering, the Newey-West covariance as one product, the shared Jacobian of a
window, and the multi-joint update on threads. No timing here (machines are noisy): the
figures are `fesapp bench control`'s."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from fesapp.control import refine
from fesapp.control.config import CLINICAL_MODE, with_options
from fesapp.control.multijoint.engine import MultiJointEngine
from fesapp.control.multijoint.scenario import load_multi_scenario, run_multi_trial
from fesapp.control.refine import (
    FitBounds,
    Predictor,
    Prior,
    TrialWindow,
    fit,
    min_jerk_continuous,
    predict,
    sensitivity,
    transfer,
)

N, TS = 200, 0.01
KERNEL = np.array([2.0])
TRUTH = np.array([0.9, 6.0, 0.5, 120.0, 0.8])
BOUNDS = FitBounds.around([0.6, 4, 0.2, 100], [1.2, 8, 0.6, 140], N).with_gain(0.3, 3.0)


def direct_predict(x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float):
    """The model as first written: one filter over the whole input `g u + k B_T r~`."""
    zeta, omega, k, T = (float(v) for v in x[:4])
    g = float(x[4]) if len(x) > 4 else 1.0
    num, den = transfer(zeta, omega, k, Ts)
    v = g * window.u + k * min_jerk_continuous(kernel, T, window.u.shape[1])[None]
    return lfilter(num, den, v, axis=1)


def direct_meat(J: np.ndarray, r: np.ndarray, lag: int) -> np.ndarray:
    """Newey-West as its definition: `sum_l w_l (G_l + G_l^T)`, lag by lag."""
    sc = J * r.reshape(len(J), -1)[..., None]
    meat = np.einsum("bsi,bsj->bij", sc, sc)
    for ell in range(1, min(lag, sc.shape[1] - 1) + 1):
        G = np.einsum("bsi,bsj->bij", sc[:, ell:], sc[:, :-ell])
        meat += (1.0 - ell / (lag + 1.0)) * (G + G.transpose(0, 2, 1))
    return meat


def window(delay: int = 2, trials: int = 4, seed: int = 3) -> TrialWindow:
    rng = np.random.default_rng(seed)
    u = [np.cumsum(rng.normal(0, 0.02, size=(N, 1)), axis=0) for _ in range(trials)]
    u[0][:] = 0.0  # a trial without stimulation: g has no information there
    clean = direct_predict(TRUTH, TrialWindow(u, u, delay), KERNEL, TS)
    y = clean + rng.normal(0, 0.003, size=clean.shape)
    return TrialWindow(u, list(y), delay)


def test_the_linear_split_is_the_direct_model_to_round_off():
    w = window()
    for x in (TRUTH, TRUTH[:4], np.array([1.3, 3.0, 0.0, 77.4, 2.0])):
        want = direct_predict(x, w, KERNEL, TS)
        got = predict(x, w, KERNEL, TS)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


def test_cached_filtering_gives_predicts_numbers_exactly():
    """Steps in g and T reuse the filtered input; the numbers are predict's bit for bit, in
    any order of evaluation (the cache is only a cache)."""
    w = window()
    model = Predictor(w, KERNEL, TS, keep=2)
    xs = [TRUTH + d for d in np.diag([1e-4, 1e-4, 1e-4, 0.5, 1e-4])] + [TRUTH]
    xs += [TRUTH * [1, 1, 1, 1, 1.1], TRUTH * [1, 1, 1, 0.9, 1], TRUTH * [1.1, 1, 1, 1, 1]]
    for x in xs + xs[::-1]:
        assert np.array_equal(model(x), predict(x, w, KERNEL, TS))


def test_newey_west_as_one_product_is_the_sum_over_lags():
    w = window(trials=3)
    for lag in (1, 7, 40, N + 5):  # also more lags than the trial has samples
        s = sensitivity(TRUTH, w, KERNEL, TS, 0.005, hac_lag=lag)
        r, J = refine._jacobian(TRUTH, w, KERNEL, TS)
        want = direct_meat(J, r, lag)
        np.testing.assert_allclose(s.meat, want, rtol=1e-12, atol=1e-14 * np.abs(want).max())


def test_a_windows_jacobian_is_kept_and_is_the_fresh_one():
    """The drift test, the stale-k test and the k shown ask for the same x on the same
    window: the second ask is the first's numbers, and equals a fresh window's."""
    w = window()
    a = sensitivity(TRUTH, w, KERNEL, TS, 0.005)
    b = sensitivity(TRUTH, w, KERNEL, TS, 0.005, hac_lag=40)
    fresh = sensitivity(TRUTH, window(), KERNEL, TS, 0.005, hac_lag=40)
    for got in (a, b):
        assert np.array_equal(got.F, fresh.F) and np.array_equal(got.g, fresh.g)
        assert got.sigma2 == fresh.sigma2
    assert np.array_equal(b.meat, fresh.meat)
    r, J = refine._jacobian(TRUTH, w, KERNEL, TS)
    assert not (r.flags.writeable or J.flags.writeable)  # shared: nobody may change them
    for i in range(6):  # bounded: a few x per window
        sensitivity(TRUTH + 1e-3 * i, w, KERNEL, TS, 0.005)
    assert len(w._jacobians) <= refine._JACOBIANS_KEPT
    # g carries no information on the unstimulated trial: exactly zero, as before
    assert np.all(a.F[0, 4, :] == 0.0)


def test_the_fit_reaches_the_direct_models_optimum(monkeypatch):
    """The same optimum to well within the solver's own tolerances (ftol, xtol 1e-6): the
    round-off of the split moves where the solver stops, not where the optimum is."""
    w = window()
    starts = [np.array([0.7, 5.0, 0.3, 110.0, 1.0]), np.array([1.1, 7.0, 0.6, 130.0, 1.2])]
    prior = Prior(4, 1.0, 0.5)
    fast = fit(starts, w, KERNEL, TS, BOUNDS, prior=prior)
    monkeypatch.setattr(Predictor, "__call__", lambda self, x: direct_predict(x, w, KERNEL, TS))
    slow = fit(starts, w, KERNEL, TS, BOUNDS, prior=prior)
    np.testing.assert_allclose(fast.params, slow.params, rtol=1e-7)
    assert fast.params[3] == slow.params[3]  # the same whole-sample T
    assert fast.cost == pytest.approx(slow.cost, rel=1e-7)


REACH3 = Path(__file__).resolve().parents[2] / "fesapp" / "scenarios" / "reach3.json"


def test_threads_over_joints_decide_what_one_thread_decides():
    data = json.loads(REACH3.read_text())
    data.update(N=200, trials=4)
    data["grid"] = {"zeta": [0.7, 1.0], "omega": [4, 6, 9], "k": [0.3, 0.5], "T": [120, 160]}
    for jd, T in zip(data["joints"], (150, 140, 125), strict=True):
        jd["patient"][0]["T"] = T
    runs = []
    for workers in (1, 3):
        ms = load_multi_scenario(data)
        configs = [with_options(j.scenario.config, **CLINICAL_MODE) for j in ms.joints]
        engine = MultiJointEngine(
            list(zip(ms.banks(), configs, strict=True)), ms.coupling_model, workers=workers
        )
        arm = ms.arm()
        out = []
        for k in range(1, 5):
            u, y, _ = run_multi_trial(arm, engine, k)
            up = engine.update(u, y)
            out.append((u, y, engine.next_input(), [j.model for j in up.joints], up.k_estimates))
        runs.append(out)
    for (u1, y1, n1, m1, k1), (u3, y3, n3, m3, k3) in zip(*runs, strict=True):
        assert np.array_equal(u1, u3) and np.array_equal(y1, y3) and np.array_equal(n1, n3)
        assert m1 == m3 and k1 == k3


def _noisy_run(monkeypatch=None, trials: int = 10):
    """A delayed patient with sensor noise (the optimum is not exact) that changes at trial 6
    (dynamics, effort and duration), in clinical mode; with `monkeypatch`, every fit starts as
    before the warm starts (the delay fits from the fit at the current delay, the second
    opinion from the selected candidate) and every neighbour delay is fitted (no bound spares
    a fit)."""
    from fesapp.control.clinical.state import ClinicalState
    from fesapp.control.config import engine_config
    from fesapp.control.scenario import load_scenario
    from fesapp.control.scenario import simulate as run_scenario
    from fesapp.scenarios import builtin_data

    if monkeypatch is not None:
        monkeypatch.setattr(ClinicalState, "_second_start", lambda self, q: None)
        monkeypatch.setattr(
            ClinicalState, "_delay_start", lambda self, seg, d: (seg.fit.params, None)
        )
    data = dict(builtin_data("paper"))
    data["patient"] = [
        {"from_trial": 1, "zeta": 0.7, "omega": 8, "k": 0.3, "T": 200},
        {"from_trial": 6, "zeta": 0.9, "omega": 6, "k": 0.45, "T": 230},
    ]
    data.update(trials=trials, input_delay_ms=30, noise={"std": 0.01, "seed": 4})
    return run_scenario(load_scenario(data), engine_config("clinical", check_after=None))


def test_warm_starts_reach_the_optimum_the_cold_starts_reach(monkeypatch):
    """Warm starts (and the neighbour-delay fits their bound spares) change where the solver
    starts, not what it finds: the same delays, selections and change detections, and the
    same model to within the solver's tolerance."""
    warm = _noisy_run()
    cold = _noisy_run(monkeypatch)
    for a, b in zip(warm, cold, strict=True):
        ua, ub = a.update, b.update
        assert ua.clinical.delay_s == ub.clinical.delay_s
        assert ua.index == ub.index and ua.clinical.change_detected == ub.clinical.change_detected
        ea, eb = ua.estimate, ub.estimate
        np.testing.assert_allclose(
            [ea.zeta, ea.omega, ea.k], [eb.zeta, eb.omega, eb.k], rtol=1e-4, atol=1e-4
        )
        assert abs(ea.T - eb.T) <= 1
        assert ua.k_estimate == pytest.approx(ub.k_estimate, abs=2e-3)


def _loop_k_standard_errors(s):
    """k_standard_errors_of as first written: one _k_row per suffix."""
    suffix = refine._suffix(s.F)
    meat = None if s.meat is None else refine._suffix(s.meat)
    out = np.full(len(suffix), np.inf)
    for b, F in enumerate(suffix):
        row = refine._k_row(F)
        if row is not None and row[2] > 0:
            var = s.sigma2 * row[2]
            if meat is not None:
                var = max(var, float(row @ meat[b] @ row))
            out[b] = np.sqrt(var)
    return out


def _loop_change_point_scores(s):
    F_suf, g_suf = refine._suffix(s.F), refine._suffix(s.g)
    out = np.zeros(len(F_suf))
    for j in range(1, len(F_suf)):
        scaled = refine._scaled(F_suf[j])
        if scaled is None:
            continue
        Fs, d, m = scaled
        gs = g_suf[j][m] / d
        out[j] = float(gs @ np.linalg.solve(Fs, gs)) / s.sigma2
    return out


def test_the_suffix_algebra_on_stacks_gives_the_loops_numbers_exactly():
    """The standard errors of k, the drop-the-first-trials shifts and the change-point scores
    invert every suffix's information in one call per stack: the loop's numbers bit for bit,
    also where g has no information (unstimulated trials last) or k none (a converged
    window: every suffix left out as undetermined)."""
    cases = []
    for trials, x in ((6, TRUTH), (6, TRUTH[:4]), (3, TRUTH), (9, TRUTH * [1.1, 0.9, 1, 1, 1])):
        w = window(trials=trials)
        cases.append(sensitivity(x, w, KERNEL, TS, 0.005, hac_lag=40))
    w = window(trials=5)
    w.u[-2:] = 0.0  # the last two trials unstimulated: the last suffixes leave g out
    cases.append(sensitivity(TRUTH, w, KERNEL, TS, 0.005, hac_lag=40))
    s = cases[0]
    F = s.F.copy()
    F[:, 2, :] = F[:, :, 2] = 0.0  # k without information
    cases.append(refine.Sensitivity(F, s.g, s.sigma2, s.meat))
    F = s.F.copy()
    F[:, 1, :] = F[:, 0, :] * 1e-3  # two parameters that trade off exactly
    F[:, :, 1] = F[:, :, 0] * 1e-3
    cases.append(refine.Sensitivity(F, s.g, s.sigma2, s.meat))
    for s in cases:
        assert np.array_equal(refine.k_standard_errors_of(s), _loop_k_standard_errors(s))
        # k_without_first's shifts: row k of each suffix's inverse times its score
        F_suf, g_suf = refine._suffix(s.F), refine._suffix(s.g)
        got = refine._k_rows(F_suf[1:])
        for j in range(1, len(F_suf)):
            want = refine._k_row(F_suf[j])
            if want is not None:
                assert float(got[j - 1] @ g_suf[j]) == float(want @ g_suf[j])
        assert np.array_equal(refine.change_point_scores_of(s), _loop_change_point_scores(s))
        rows = refine._k_rows(refine._suffix(s.F))
        for F, row in zip(refine._suffix(s.F), rows, strict=True):
            want = refine._k_row(F)
            assert (row is None and want is None) or np.array_equal(row, want)


def test_the_models_filter_is_lfilter():
    """The prediction calls the function lfilter calls for these filters, without its argument
    checks: the same numbers."""
    w = window()
    num, den = transfer(*TRUTH[:3], TS)
    for x, axis in ((w.u, 1), (min_jerk_continuous(KERNEL, 117.3, N), 0)):
        assert np.array_equal(refine._filter()(num, den, x, axis), lfilter(num, den, x, axis=axis))


def test_the_reference_and_the_filter_coefficients_are_their_definitions_bit_for_bit():
    """min_jerk_continuous and transfer as first written (np.clip over np.arange; numpy
    scalars): the faster forms compute the same numbers."""
    from fesapp.control.plant import zoh_joint

    rng = np.random.default_rng(5)
    for T in [0.3, 1.0, 57.5, 199.999, 200.0, 450.25, *rng.uniform(1, 400, 50)]:
        s = np.clip(np.arange(N) / max(T, 1.0), 0.0, 1.0)
        want = (s**3 * (10.0 - 15.0 * s + 6.0 * s * s))[:, None] * KERNEL[None, :]
        assert np.array_equal(min_jerk_continuous(KERNEL, T, N), want)
    for zeta, omega, k in rng.uniform([0.05, 0.2, 0.0], [2.5, 20.0, 1.2], (200, 3)):
        A, B = zoh_joint(zeta, omega, k, TS)
        tr, det = A[0, 0] + A[1, 1], A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        num, den = transfer(zeta, omega, k, TS)
        assert np.array_equal(num, [0.0, B[0], (A @ B)[0] - tr * B[0]])
        assert np.array_equal(den, [1.0, -tr, det])


def test_the_fits_residual_is_y_minus_the_prediction_bit_for_bit():
    w = window()
    model = Predictor(w, KERNEL, TS)
    for x in (TRUTH, TRUTH[:4], TRUTH * [1.1, 0.9, 1.2, 1.05, 0.7]):
        out = np.empty_like(w.y)
        model.residual_into(x, w.y, out)
        assert np.array_equal(out, w.y - predict(x, w, KERNEL, TS))
