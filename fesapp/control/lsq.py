"""The clinical fit's least squares (refine.fit): scipy's trust-region reflective method
(`scipy.optimize.least_squares(method="trf")`) for the one case the fit uses, without the
general machinery around it.

The case: bounds [0, 1] on every (scaled) parameter, the Jacobian by forward differences with
a relative step (`diff_step`), the linear loss, `x_scale` 1, the exact trust-region solver
(an SVD of the Jacobian per iteration). For it, `least_squares` wraps the residual function in
`VectorFunction` (copies and comparisons of x and f per call) and its Jacobian in
`approx_derivative` (the step and the bounds worked out again on every call); with a handful
of parameters and a residual of a few thousand samples that overhead is about a third of the
fit's time, paid ~30 times per fit and ~15 fits per multi-joint update.

`least_squares_box` does the same operations on the same operands in the same order (the loop
is `scipy.optimize._lsq.trf.trf_bounds`, the Jacobian `scipy.optimize._numdiff`'s 2-point
difference; the small helpers are scipy's own), so its result is bit for bit
`least_squares(..., bounds=(0, 1), diff_step=..., ftol=..., xtol=..., gtol=...)`'s, as
tests/control/test_lsq.py checks on real fits. Where scipy's private helpers are not there
(another scipy), it calls `least_squares` itself.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from types import SimpleNamespace

import numpy as np
from numpy.linalg import norm


@cache
def _scipy() -> SimpleNamespace | None:
    """scipy's own pieces of the method (imported on first use: `fesapp simulate` in paper
    mode imports no scipy); None where this scipy does not have them."""
    try:
        from scipy.linalg import get_lapack_funcs
        from scipy.optimize._lsq.common import (
            check_termination,
            compute_grad,
            make_strictly_feasible,
            solve_lsq_trust_region,
            update_tr_radius,
        )
        from scipy.optimize._lsq.trf import select_step
    except ImportError:  # pragma: no cover - depends on the installed scipy
        return None
    gesdd, gesdd_lwork = get_lapack_funcs(
        ("gesdd", "gesdd_lwork"), (np.zeros(1),), ilp64="preferred"
    )
    sp = SimpleNamespace(
        gesdd=gesdd, gesdd_lwork=gesdd_lwork, check_termination=check_termination,
        compute_grad=compute_grad, make_strictly_feasible=make_strictly_feasible,
        solve_lsq_trust_region=solve_lsq_trust_region, update_tr_radius=update_tr_radius,
        select_step=select_step,
    )  # fmt: skip
    # scipy's private pieces may change between releases without notice: the loop is used only
    # where it gives least_squares' own answer on a probe, else least_squares itself
    return sp if _agrees_with_scipy(sp) else None


def _probe(z: np.ndarray) -> np.ndarray:
    """A small nonlinear residual, solved inside the box in a few trust-region iterations."""
    t = np.linspace(0.0, 1.0, 25)
    return np.exp(-3.0 * z[0] * t) * (1.0 + z[1]) - (1.4 * np.exp(-0.5 * t) + 0.1 * t)


def _agrees_with_scipy(sp: SimpleNamespace) -> bool:
    from scipy.optimize import least_squares

    opts = dict(diff_step=1e-4, ftol=1e-8, xtol=1e-8, gtol=1e-10, max_nfev=50)
    x0 = np.array([0.7, 0.2])
    try:
        ours = _box(sp, _probe, x0, **opts)
        theirs = least_squares(_probe, x0, bounds=(0.0, 1.0), **opts).x
    except Exception:  # any failure of scipy's internals: least_squares itself
        return False
    return bool(np.array_equal(ours, theirs))


EPS = np.finfo(float).eps
_SQRT_EPS = float(EPS**0.5)


def least_squares_box(
    fun: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    diff_step: float,
    ftol: float,
    xtol: float,
    gtol: float,
    max_nfev: int,
    fun_into: Callable[[np.ndarray, np.ndarray], None] | None = None,
) -> np.ndarray:
    """The solution x of `least_squares(fun, x0, bounds=(0.0, 1.0), diff_step=diff_step,
    ftol=ftol, xtol=xtol, gtol=gtol, max_nfev=max_nfev)` (method "trf"), bit for bit. Raises
    what it raises: ValueError for a start outside the box or a residual that is not finite at
    it (or a Jacobian with NaN, from the SVD), LinAlgError where the SVD does not converge.
    `fun_into(x, out)`, if given, writes `fun(x)` (1-d, of f0's size) into `out`: the Jacobian's
    differences are then taken in their rows, without an array per evaluation."""
    sp = _scipy()
    if sp is None:  # pragma: no cover - depends on the installed scipy
        from scipy.optimize import least_squares

        return least_squares(
            fun, x0, bounds=(0.0, 1.0), diff_step=diff_step, ftol=ftol, xtol=xtol, gtol=gtol,
            max_nfev=max_nfev,
        ).x  # fmt: skip
    return _box(
        sp, fun, x0, diff_step=diff_step, ftol=ftol, xtol=xtol, gtol=gtol, max_nfev=max_nfev,
        fun_into=fun_into,
    )  # fmt: skip


def _box(
    sp: SimpleNamespace,
    fun: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    diff_step: float,
    ftol: float,
    xtol: float,
    gtol: float,
    max_nfev: int,
    fun_into: Callable[[np.ndarray, np.ndarray], None] | None = None,
) -> np.ndarray:
    """`least_squares_box` with scipy's pieces `sp`."""
    for tol, name in ((ftol, "ftol"), (xtol, "xtol"), (gtol, "gtol")):
        if tol < EPS:  # least_squares warns and disables the test; the fit never asks that
            raise ValueError(f"{name} below the machine epsilon")
    x0 = np.atleast_1d(x0).astype(float)
    n = x0.size
    lb = np.resize(np.asarray(0.0), n)
    ub = np.resize(np.asarray(1.0), n)
    if not np.all((x0 >= lb) & (x0 <= ub)):
        raise ValueError("Initial guess is outside of provided bounds")
    x0 = sp.make_strictly_feasible(x0, lb, ub)

    def f_of(x: np.ndarray) -> np.ndarray:
        f = np.atleast_1d(fun(x))
        if f.ndim != 1:
            raise ValueError("`fun` must return at most 1-d array_like.")
        return f

    f0 = f_of(x0.copy())
    J0 = _jacobian(f_of, x0, f0, diff_step, lb, ub, fun_into)
    if not np.all(np.isfinite(f0)):
        raise ValueError("Residuals are not finite in the initial point.")
    return _trf_bounds(
        sp, f_of, x0, f0, J0, lb, ub, ftol, xtol, gtol, max_nfev, diff_step, fun_into
    )


def _jacobian(
    fun: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    f0: np.ndarray,
    rel_step: float,
    lb: np.ndarray,
    ub: np.ndarray,
    fun_into: Callable[[np.ndarray, np.ndarray], None] | None = None,
) -> np.ndarray:
    """`approx_derivative(fun, x0, f0=f0, method="2-point", rel_step=rel_step, bounds=(lb,
    ub))`: the relative step (`_compute_absolute_step`), turned back or shortened at a bound
    (`_adjust_scheme_to_bounds`, one-sided), one evaluation per parameter
    (`_dense_difference`); J is the transpose of a row-major array, as there."""
    # The step per parameter in Python floats: the same IEEE operations as numpy's on 5-vectors
    # (each a multiply, add or compare), without ~20 small-array calls per Jacobian.
    n = x0.size
    xs = x0.tolist()
    h: list[float] = []
    for xi, lo, hi in zip(xs, lb.tolist(), ub.tolist(), strict=True):
        # _compute_absolute_step
        sign = 1.0 if xi >= 0 else -1.0
        hi_step = rel_step * sign * abs(xi)
        if (xi + hi_step) - xi == 0:
            hi_step = _SQRT_EPS * sign * max(1.0, abs(xi))
        # _adjust_scheme_to_bounds(x0, h, 1, "1-sided", lb, ub)
        lower_dist, upper_dist = xi - lo, hi - xi
        x = xi + hi_step
        fitting = abs(hi_step) <= max(lower_dist, upper_dist)
        if fitting:
            if x < lo or x > hi:
                hi_step *= -1
        elif upper_dist >= lower_dist:
            hi_step = upper_dist / 1
        else:
            hi_step = -lower_dist / 1
        h.append(hi_step)
    # _dense_difference, "2-point"
    J_transposed = np.empty((n, f0.size))
    for i in range(n):
        x1 = np.copy(x0)
        x1[i] = xs[i] + h[i]
        if fun_into is None:
            row = np.subtract(fun(x1), f0, out=J_transposed[i])  # (f(x1) - f0) / dx, in place
        else:
            row = J_transposed[i]
            fun_into(x1, row)  # f(x1) written into the row itself: the same numbers
            np.subtract(row, f0, out=row)
        row /= (xs[i] + h[i]) - xs[i]
    return J_transposed.T


_LWORK: dict[tuple[int, int], int] = {}


def _lwork(sp: SimpleNamespace, m: int, n: int) -> int:
    """The optimal work size scipy.linalg.svd asks gesdd for (`_compute_lwork`), per shape."""
    if (m, n) not in _LWORK:
        work, info = sp.gesdd_lwork(m, n, compute_uv=1, full_matrices=0)
        if info != 0:
            raise ValueError(f"Internal work array size computation failed: {info}")
        _LWORK[m, n] = int(work.real)
    return _LWORK[m, n]


def _svd(
    sp: SimpleNamespace, a: np.ndarray, overwrite: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`scipy.linalg.svd(a, full_matrices=False)`: the same LAPACK call with the same work
    size, without the wrapper's per-call lookups and work-size query. `overwrite` with a
    column-major `a`: LAPACK works in `a` itself instead of a copy (what scipy hands it is
    such a copy of `a`: the same numbers)."""
    if not np.isfinite(a).all():
        raise ValueError("array must not contain infs or NaNs")
    u, s, vt, info = sp.gesdd(
        a, compute_uv=1, lwork=_lwork(sp, *a.shape), full_matrices=0, overwrite_a=overwrite
    )
    if info > 0:
        raise np.linalg.LinAlgError("SVD did not converge")
    if info < 0:
        raise ValueError(f"illegal value in {-info}th argument of internal gesdd")
    return u, s, vt


_ABOVE_ZERO = float(np.nextafter(0.0, 1.0))
_BELOW_ONE = float(np.nextafter(1.0, 0.0))


def _cl_scaling(x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`CL_scaling_vector(x, g, lb=0, ub=1)`: the Coleman-Li scaling, with the bounds' isfinite
    tests (always true here) left out; the same values, element by element in Python floats
    (`1 - x`, `x - 0`) instead of six masked numpy operations on a 5-vector."""
    v, dv = [], []
    for xi, gi in zip(x.tolist(), g.tolist(), strict=True):
        if gi < 0:
            v.append(1.0 - xi)
            dv.append(-1.0)
        elif gi > 0:
            v.append(xi - 0.0)
            dv.append(1.0)
        else:
            v.append(1.0)
            dv.append(0.0)
    return np.array(v), np.array(dv)


def _interior(x: np.ndarray) -> np.ndarray:
    """`make_strictly_feasible(x, lb=0, ub=1, rstep=0)`: a point on or past a bound moved to
    the nearest float inside; the same values."""
    out = x.copy()
    out[x <= 0.0] = _ABOVE_ZERO
    out[x >= 1.0] = _BELOW_ONE
    return out


def _trf_bounds(
    sp, fun, x0, f0, J0, lb, ub, ftol, xtol, gtol, max_nfev, rel_step, fun_into=None
) -> np.ndarray:
    """`scipy.optimize._lsq.trf.trf_bounds` with x_scale 1, no loss function, the exact
    trust-region solver, no callback; the Jacobian `_jacobian` at every accepted x."""
    x = x0.copy()
    f = f0
    nfev = 1
    J = J0
    m, n = J.shape
    cost = 0.5 * np.dot(f, f)
    g = sp.compute_grad(J, f)
    # x_scale 1 (check_x_scale(None)): trf_bounds' products with scale and scale_inv multiply
    # by 1.0, which leaves every float as it is, so they are left out
    v, dv = _cl_scaling(x, g)
    Delta = norm(x0 / v**0.5)
    if Delta == 0:
        Delta = 1.0
    f_augmented = np.zeros(m + n)
    # column-major, as LAPACK wants it (scipy's is row-major and copied by f2py on each call)
    J_augmented = np.empty((m + n, n), order="F")
    alpha = 0.0  # "Levenberg-Marquardt" parameter
    termination_status = None
    while True:
        v, dv = _cl_scaling(x, g)
        g_norm = norm(g * v, ord=np.inf)
        if g_norm < gtol:
            termination_status = 1
        if termination_status is not None or nfev == max_nfev:
            break
        d = v**0.5
        diag_h = g * dv
        g_h = d * g
        f_augmented[:m] = f
        np.multiply(J, d, out=J_augmented[:m])
        # J_h row-major as scipy's (a view of its row-major J_augmented): select_step's
        # products with it are then the same BLAS calls
        J_h = np.ascontiguousarray(J_augmented[:m])
        J_augmented[m:] = np.diag(diag_h**0.5)
        U, s, V = _svd(sp, J_augmented, overwrite=True)  # J_augmented is refilled next time
        V = V.T
        uf = U.T.dot(f_augmented)
        theta = max(0.995, 1 - g_norm)  # step back ratio from the bounds
        actual_reduction = -1
        while actual_reduction <= 0 and nfev < max_nfev:
            p_h, alpha, _ = sp.solve_lsq_trust_region(n, m, uf, s, V, Delta, initial_alpha=alpha)
            p = d * p_h  # the trust-region solution in the original space
            step, step_h, predicted_reduction = sp.select_step(
                x, J_h, diag_h, g_h, p, p_h, d, Delta, lb, ub, theta
            )
            x_new = _interior(x + step)
            f_new = fun(x_new)
            nfev += 1
            step_h_norm = norm(step_h)
            if not np.all(np.isfinite(f_new)):
                Delta = 0.25 * step_h_norm
                continue
            cost_new = 0.5 * np.dot(f_new, f_new)
            actual_reduction = cost - cost_new
            Delta_new, ratio = sp.update_tr_radius(
                Delta, actual_reduction, predicted_reduction, step_h_norm,
                step_h_norm > 0.95 * Delta,
            )  # fmt: skip
            step_norm = norm(step)
            termination_status = sp.check_termination(
                actual_reduction, cost, step_norm, norm(x), ratio, ftol, xtol
            )
            if termination_status is not None:
                break
            alpha *= Delta / Delta_new
            Delta = Delta_new
        if actual_reduction > 0:
            x = x_new
            if termination_status is not None or nfev == max_nfev:
                # trf_bounds computes the Jacobian at the solution here and stops at the top
                # of the loop: for the result's jac and grad, not for x (a sixth of a fit's
                # evaluations)
                break
            f = f_new
            cost = cost_new
            J = _jacobian(fun, x, f, rel_step, lb, ub, fun_into)
            g = sp.compute_grad(J, f)
    return x
