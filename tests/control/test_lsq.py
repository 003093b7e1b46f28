"""The clinical fit's least squares (lsq.least_squares_box) is scipy's least_squares bit for
bit on the one case the fit uses (box [0, 1], forward differences with a relative step): the
same x after the same iterations, the same errors where scipy raises."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from fesapp.control.lsq import least_squares_box
from fesapp.control.refine import FitBounds, Predictor, Prior, TrialWindow, predict

N, TS = 200, 0.01
KERNEL = np.array([1.5])
TRUTH = np.array([0.8, 6.0, 0.4, 130.0, 0.9])
BOUNDS = FitBounds.around([0.5, 3, 0.1, 100], [1.5, 9, 0.7, 160], N).with_gain(0.3, 3.0)
# a box without the truth (omega 6, T 130): the solution on omega's bound, steps cut there
NARROW = FitBounds(np.array([0.5, 3.0, 0.1, 100.0, 0.3]), np.array([1.5, 5.0, 0.7, 125.0, 3.0]))
OPTS = dict(diff_step=1e-4, ftol=1e-6, xtol=1e-6, gtol=1e-8)


def _window(trials: int = 4, delay: int = 2, seed: int = 5) -> TrialWindow:
    rng = np.random.default_rng(seed)
    u = [np.cumsum(rng.normal(0, 0.02, size=(N, 1)), axis=0) for _ in range(trials)]
    u[0][:] = 0.0  # no stimulation: g has no information on this trial
    clean = predict(TRUTH, TrialWindow(u, u, delay), KERNEL, TS)
    return TrialWindow(u, list(clean + rng.normal(0, 0.004, size=clean.shape)), delay)


def _residual(window: TrialWindow, bounds: FitBounds, prior: Prior | None):
    """refine.fit's residual of the scaled parameters z in [0, 1]."""
    scale = np.maximum(bounds.hi - bounds.lo, 1e-6)
    model = Predictor(window, KERNEL, TS)

    def residual(z: np.ndarray) -> np.ndarray:
        x = bounds.lo + z * scale
        r = (window.y - model(x)).ravel()
        if prior is None:
            return r
        return np.concatenate([r, [prior.weight * (x[prior.index] - prior.mean)]])

    return residual, scale


def _both(fun, z0, **opts):
    """(scipy's x or its error, least_squares_box's x or its error)."""
    out = []
    for solve in (
        lambda: least_squares(fun, z0, bounds=(0.0, 1.0), **opts).x,
        lambda: least_squares_box(fun, z0, **opts),
    ):
        try:
            out.append(solve())
        except (ValueError, np.linalg.LinAlgError) as e:
            out.append((type(e), str(e)))
    return out


STARTS = [
    np.array([0.6, 4.0, 0.2, 110.0, 1.0]),
    np.array([1.4, 8.5, 0.65, 155.0, 1.4]),
    TRUTH,
    np.array([0.05, 0.2, 0.0, 2.0, 0.3]),  # the box's corner: steps turned back at the bounds
]


@pytest.mark.parametrize("max_nfev", [60, 3])
@pytest.mark.parametrize("box", ["gain", "no gain", "narrow"])
def test_the_fits_problems_are_solved_bit_for_bit_as_scipy_does(max_nfev, box):
    bounds = {"gain": BOUNDS, "narrow": NARROW}.get(box, FitBounds(BOUNDS.lo[:4], BOUNDS.hi[:4]))
    prior = Prior(4, 1.0, 0.5) if len(bounds.lo) > 4 else None
    for trials, delay in ((1, 0), (4, 2), (7, 3)):
        residual, scale = _residual(_window(trials, delay), bounds, prior)
        for x0 in STARTS:
            x0 = x0[: len(bounds.lo)]
            z0 = np.clip((x0 - bounds.lo) / scale, 1e-9, 1 - 1e-9)
            want, got = _both(residual, z0, max_nfev=max_nfev, **OPTS)
            assert np.array_equal(want, got), (trials, delay, x0)


def test_a_residual_that_fails_at_a_step_shrinks_the_step_as_scipy_does():
    """Calls 7 and 8 (the first trust-region step, after the start and its Jacobian, and the
    shorter one after it) are not finite: the step shrinks twice and the solve goes on."""
    residual, scale = _residual(_window(3), BOUNDS, Prior(4, 1.0, 0.5))
    z0 = np.clip((STARTS[1] - BOUNDS.lo) / scale, 1e-9, 1 - 1e-9)
    out = []
    for solve in (
        lambda f: least_squares(f, z0, bounds=(0.0, 1.0), max_nfev=60, **OPTS).x,
        lambda f: least_squares_box(f, z0, max_nfev=60, **OPTS),
    ):
        calls = iter(range(1, 10**6))

        def holed(z: np.ndarray, calls=calls) -> np.ndarray:
            return residual(z) * (np.nan if next(calls) in (7, 8) else 1.0)

        out.append(solve(holed))
    assert np.array_equal(*out)


def test_the_same_errors_as_scipy():
    residual, _ = _residual(_window(2), BOUNDS, None)
    z0 = np.full(5, 0.5)
    nan_start = lambda z: residual(z) * np.nan  # noqa: E731
    want, got = _both(nan_start, z0, max_nfev=60, **OPTS)
    assert want == got and want[0] is ValueError
    want, got = _both(residual, np.full(5, 1.5), max_nfev=60, **OPTS)  # outside the box
    assert want == got and want[0] is ValueError


def test_a_generic_problem_too():
    """Rosenbrock on the box (its optimum at a bound's corner, the steps turned back)."""

    def rosen(z: np.ndarray) -> np.ndarray:
        return np.array([10 * (z[1] - z[0] ** 2), 1 - z[0], 0.3 * (z[2] - z[0] * z[1])])

    for z0 in ([0.1, 0.9, 0.5], [0.999, 0.001, 0.2], [1e-9, 1 - 1e-9, 0.5]):
        want, got = _both(rosen, np.array(z0), max_nfev=100, **OPTS)
        assert np.array_equal(want, got)


def test_the_unit_box_helpers_are_scipys():
    """The Coleman-Li scaling and the step back inside the box, for the box [0, 1]: scipy's
    values, at and past the bounds and for a zero gradient too."""
    from scipy.optimize._lsq.common import CL_scaling_vector, make_strictly_feasible

    from fesapp.control.lsq import _cl_scaling, _interior

    rng = np.random.default_rng(2)
    lb, ub = np.zeros(6), np.ones(6)
    edges = [0.0, -0.0, 1.0, 1e-300, 1 - 1e-16, -0.2, 1.3]
    for _ in range(300):
        x = rng.uniform(-0.1, 1.1, 6)
        x[rng.integers(6)] = edges[rng.integers(len(edges))]
        g = rng.normal(size=6) * (rng.uniform(size=6) > 0.3)
        for got, want in zip(_cl_scaling(x, g), CL_scaling_vector(x, g, lb, ub), strict=True):
            assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
        assert np.array_equal(_interior(x), make_strictly_feasible(x, lb, ub, rstep=0))


def test_scipys_private_pieces_are_used_only_where_they_still_give_least_squares_answer():
    # another scipy may change its private helpers: the probe then sends every fit to
    # least_squares itself instead of a loop that no longer matches it
    from types import SimpleNamespace

    from fesapp.control import lsq

    sp = lsq._scipy()
    assert sp is not None and lsq._agrees_with_scipy(sp)  # this scipy: the fast loop
    changed = SimpleNamespace(**vars(sp))
    changed.select_step = lambda *a: (_ for _ in ()).throw(TypeError("new signature"))
    assert not lsq._agrees_with_scipy(changed)
    drifted = SimpleNamespace(**vars(sp))
    drifted.check_termination = lambda *a: 2  # a changed stopping rule: stops at one step
    assert not lsq._agrees_with_scipy(drifted)
