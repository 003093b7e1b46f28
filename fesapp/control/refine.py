"""Local refinement of the selected model (clinical mode): a continuous least-squares fit of
(zeta, omega, k, T) to the trials since the last detected change of the patient.

The bank's grid is coarse (the paper's: omega 2, 5, 8, 11; T every 40 samples), so a patient
between grid points is explained by no candidate: the argmin then chatters between neighbours
and the reference keeps a T mismatch that no learning removes. The bank still does the global
part (which region of the parameter box explains the data); this module does the local part,
an output-error fit started from the bank's best candidates and from the previous estimate.

Model of trial b: `y_b = G_{zeta,omega,k} (k B_T r~ + g u_b)` with the applied input u_b, i.e. the
candidate structure of emmilc.md section 2 with continuous parameters, and g the stimulation's
effectiveness: how much muscle input one unit of the calibrated stimulation map delivers. The
paper's model has g = 1; on a rig no map is exact (the ramp's fit) and FES fatigue lowers g
during a session, and at steady state only k -> infinity can absorb a g != 1 in a model without
it (DC gain of G_k is 1 / (1 + k)), so the k shown would run to the fit's bound. A parameter
vector of 4 entries has g = 1 fixed; one of 5 fits g too (`FitBounds.with_gain`).
G is the zero-order-hold discretisation of a second-order system, so its transfer function is
`z^-1 (b1 + b0 z^-1) / (1 - tr(A) z^-1 + det(A) z^-2)` (Cayley-Hamilton on the 2x2 A), and a
whole window of trials is one `lfilter` call. G is linear, so `G (k B_T r~ + g u) = g (G u) +
k (G B_T r~)`: the window's filtered input depends on the dynamics only, and a fit or a
finite-difference Jacobian that moves only g or T does not filter the window again
(`Predictor`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from fesapp.control.lsq import least_squares_box
from fesapp.control.plant import zoh_joint as zoh2

AXES = ("zeta", "omega", "k", "T", "g")  # a 4-vector stops before g (g = 1)


@dataclass(frozen=True)
class FitBounds:
    """Box of the fit: the grid's hull widened by `widen` (a patient may lie outside the grid)."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def around(cls, grid_lo: Sequence[float], grid_hi: Sequence[float], N: int) -> FitBounds:
        lo = np.array(grid_lo, dtype=float)
        hi = np.array(grid_hi, dtype=float)
        span = hi - lo
        lo2 = np.maximum(lo - 0.5 * span, [0.05, 0.2, 0.0, 2.0])
        lo2 = np.minimum(lo2, lo)  # never narrower than the grid
        hi2 = np.maximum(hi + 0.5 * span, lo2 + 1e-6)
        hi2[3] = min(hi2[3], float(N))
        lo2[3] = min(lo2[3], hi2[3] - 1.0)
        return cls(lo2, hi2)

    def with_gain(self, lo: float, hi: float) -> FitBounds:
        """The same box with the stimulation's effectiveness g fitted in [lo, hi]."""
        return FitBounds(np.append(self.lo[:4], lo), np.append(self.hi[:4], hi))


def transfer(zeta: float, omega: float, k: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """`(num, den)` of the discretised G for `scipy.signal.lfilter` (x(0) = 0, D = 0)."""
    A, B = zoh2(zeta, omega, k, Ts)
    (a00, a01), (a10, a11) = A.tolist()  # Python floats: the same IEEE operations, cheaper
    tr, det = a00 + a11, a00 * a11 - a01 * a10
    b1 = float(B[0])  # C = [1, 0]
    b0 = float((A @ B)[0]) - tr * b1  # A @ B as numpy computes it (BLAS: fused multiply-add)
    return np.array([0.0, b1, b0]), np.array([1.0, -tr, det])


def min_jerk_continuous(kernel: np.ndarray, T: float, N: int) -> np.ndarray:
    """Minimum-jerk reference with a real-valued duration T (the fit moves T continuously)."""
    s = _samples(N) / max(T, 1.0)
    np.minimum(s, 1.0, out=s)  # np.clip(s, 0, 1): s >= 0 already
    shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    return shape[:, None] * kernel[None, :]


@lru_cache(maxsize=4)
def _samples(N: int) -> np.ndarray:
    """0.0, 1.0, ..., N - 1 (what `np.arange(N) / T` converts the integers to), read-only."""
    t = np.arange(N, dtype=float)
    t.setflags(write=False)
    return t


class TrialWindow:
    """Inputs and outputs of the trials that the fit explains: arrays (trials, N, channels).
    With an input `delay` of d samples (the muscle's electromechanical delay), `u` holds the
    input as the muscle gets it, u(t - d) (0 before the trial), so every model of this module
    is `y = G (k B_T r~ + g u(t - d))`: the voluntary effort is not delayed."""

    def __init__(self, u: Sequence[np.ndarray], y: Sequence[np.ndarray], delay: int = 0) -> None:
        self.u = np.stack([np.asarray(a, dtype=float) for a in u])
        self.y = np.stack([np.asarray(a, dtype=float) for a in y])
        self.delay = int(delay)
        if self.delay:
            self.u = delayed(self.u, self.delay)
        # the output's sensitivities at a few x (`sensitivity`): the drift test, the stale-k
        # test and the k shown all linearise the same fit on the same window
        self._jacobians: dict[tuple, tuple[np.ndarray, np.ndarray, dict]] = {}

    def __len__(self) -> int:
        return len(self.u)


def delayed(u: np.ndarray, d: int) -> np.ndarray:
    """u(t - d) along the time axis (axis -2), zero for t < d."""
    out = np.zeros_like(u)
    if 0 < d < u.shape[-2]:
        out[..., d:, :] = u[..., : u.shape[-2] - d, :]
    elif d <= 0:
        out[...] = u
    return out


class Predictor:
    """`predict` for one window at many x (a fit's evaluations, a Jacobian's columns): the
    window's filtered input `G u` is kept for the last `keep` dynamics (zeta, omega, k), and
    with it the filtered references of the last two T (a Jacobian's T column steps T and its g
    column steps back), so an x that differs from a recent one only in g or T does not filter
    the window again. The numbers are `predict`'s exactly (the same operations on the same
    operands)."""

    REFERENCES = 2  # the T kept, per dynamics and of B_T r~

    def __init__(self, window: TrialWindow, kernel: np.ndarray, Ts: float, keep: int = 6) -> None:
        self._lfilter = _filter()
        self.u = window.u
        self.kernel = np.asarray(kernel, dtype=float)
        self.Ts = float(Ts)
        self.keep = keep
        # (zeta, omega, k) -> (num, den, G u, {T: G B_T r~})
        self._filtered: dict[tuple[float, float, float], tuple] = {}
        self._references: dict[float, np.ndarray] = {}  # T -> B_T r~

    def reference(self, T: float) -> np.ndarray:
        """`B_T r~` (N, channels), the last two kept (a Jacobian's columns share T)."""
        r = self._references.get(T)
        if r is None:
            if len(self._references) >= self.REFERENCES:
                self._references.pop(next(iter(self._references)))  # the oldest
            r = self._references[T] = min_jerk_continuous(self.kernel, T, self.u.shape[1])
        return r

    def __call__(self, x: np.ndarray) -> np.ndarray:
        g, Gu, k, Gr = self._parts(x)
        out = g * Gu
        out += k * Gr[None]
        return out

    def residual_into(self, x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """`out[...] = y - self(x)`: the same operations, without the prediction's array."""
        g, Gu, k, Gr = self._parts(x)
        np.multiply(Gu, g, out=out)
        out += k * Gr[None]
        np.subtract(y, out, out=out)

    def _parts(self, x: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
        """(g, G u, k, G B_T r~) of x: the prediction is `g (G u) + k (G B_T r~)`."""
        v = np.asarray(x, dtype=float).tolist()
        zeta, omega, k, T = v[:4]
        g = v[4] if len(v) > 4 else 1.0
        key = (zeta, omega, k)
        hit = self._filtered.get(key)
        if hit is None:
            num, den = transfer(zeta, omega, k, self.Ts)
            hit = (num, den, self._lfilter(num, den, self.u, 1), {})
            if self.keep > 0:
                if len(self._filtered) >= self.keep:
                    self._filtered.pop(next(iter(self._filtered)))  # the oldest
                self._filtered[key] = hit
        num, den, Gu, filtered = hit
        Gr = filtered.get(T)
        if Gr is None:
            if len(filtered) >= self.REFERENCES:
                filtered.pop(next(iter(filtered)))
            Gr = filtered[T] = self._lfilter(num, den, self.reference(T), 0)
        return g, Gu, k, Gr


@lru_cache(maxsize=1)
def _filter():
    """`scipy.signal.lfilter(num, den, x, axis)` for the model's filters: with den of more
    than one coefficient and no initial state it is scipy's `_linear_filter(num, den, x,
    axis)` after argument checks that cost more than a trial's filtering (~30 calls per fit);
    the same call, so the same numbers (test_refine_speed). lfilter itself where this scipy
    has no such function."""
    from scipy.signal import lfilter

    try:
        from scipy.signal._sigtools import _linear_filter

        # a private function may change without notice: used only while it still gives
        # lfilter's numbers on a probe (a second-order filter along axis 1, as the fit's)
        x = np.linspace(-1.0, 1.0, 60).reshape(2, 30, 1)
        num, den = np.array([0.02, 0.01]), np.array([1.0, -1.6, 0.7])
        if not np.array_equal(_linear_filter(num, den, x, 1), lfilter(num, den, x, axis=1)):
            return lfilter
    except Exception:  # pragma: no cover - depends on the installed scipy
        return lfilter
    return _linear_filter


def predict(x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float) -> np.ndarray:
    """The model's outputs for the window's inputs, (trials, N, channels); x is (zeta, omega,
    k, T) or (zeta, omega, k, T, g): `g (G u) + k (G B_T r~)`, G linear with x(0) = 0."""
    return Predictor(window, kernel, Ts, keep=0)(x)


def cost(x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float) -> float:
    """Sum of squared output errors over the window [rad^2]."""
    return _cost(window.y - predict(x, window, kernel, Ts))


def trial_costs(
    x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float
) -> tuple[float, np.ndarray]:
    """(`cost`, exactly its number, and each trial's sum of squared output errors) from one
    prediction."""
    r = window.y - predict(x, window, kernel, Ts)
    return _cost(r), np.einsum("btc,btc->b", r, r)


def _cost(r: np.ndarray) -> float:
    return float(np.einsum("btc,btc->", r, r))


@dataclass(frozen=True)
class Prior:
    """`x[index] ~ N(mean, (sigma / weight)^2)` for output noise sigma: the residual
    `weight * (x[index] - mean)` joins the output's, whose squares are in rad^2."""

    index: int
    mean: float
    weight: float


@dataclass(frozen=True)
class GaussianPrior:
    """`x ~ N(mean, sigma^2 (R^T R)^-1)` for output noise sigma, on every parameter: the
    residuals `R (x - mean)` join the output's (R in 1 / the parameters' units, times sigma;
    clinical.drift.prior_root). R may be rank-deficient (no prior in some directions)."""

    mean: np.ndarray
    root: np.ndarray


def _prior_residual(prior: Prior | GaussianPrior, x: np.ndarray) -> np.ndarray | float:
    if isinstance(prior, GaussianPrior):
        return prior.root @ (x - prior.mean)
    return prior.weight * (x[prior.index] - prior.mean)


def _prior_size(prior: Prior | GaussianPrior | None) -> int:
    if prior is None:
        return 0
    return len(prior.root) if isinstance(prior, GaussianPrior) else 1


@dataclass(frozen=True)
class Fit:
    params: np.ndarray  # (zeta, omega, k, T[, g]) with T rounded to a whole sample
    cost: float  # sum of squared output errors over the window [rad^2]
    samples: int  # number of output samples the cost sums over
    # where each start ended (T rounded), in the order of the starts; None where it failed
    ends: tuple[np.ndarray | None, ...] = ()


def fit(
    starts: Sequence[np.ndarray],
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    bounds: FitBounds,
    max_nfev: int = 60,
    prior: Prior | GaussianPrior | None = None,
) -> Fit:
    """Least-squares output-error fit from each start; the best one, T rounded. `prior`: a
    Gaussian prior on one parameter (`Prior`) or on all (`GaussianPrior`); its residual is
    added to the output's."""
    scale = np.maximum(bounds.hi - bounds.lo, 1e-6)
    model = Predictor(window, kernel, Ts)  # one for every start: they share the dynamics seen

    y = window.y
    m = y.size
    n_prior = _prior_size(prior)

    def residual_into(z: np.ndarray, out: np.ndarray) -> None:
        x = bounds.lo + z * scale
        # y - prediction (and the prior's residual after it) written once, not concatenated
        model.residual_into(x, y, out[:m].reshape(y.shape))
        if prior is not None:
            out[m:] = _prior_residual(prior, x)

    def residual(z: np.ndarray) -> np.ndarray:
        out = np.empty(m + n_prior)
        residual_into(z, out)
        return out

    best: Fit | None = None
    best_total = np.inf
    ends: list[np.ndarray | None] = []
    for x0 in starts:
        ends.append(None)
        z0 = np.clip((np.asarray(x0, dtype=float) - bounds.lo) / scale, 1e-9, 1 - 1e-9)
        try:
            # scipy's least_squares(residual, z0, bounds=(0, 1), ...), bit for bit (lsq.py)
            z = least_squares_box(
                residual, z0, max_nfev=max_nfev, diff_step=1e-4, ftol=1e-6, xtol=1e-6, gtol=1e-8,
                fun_into=residual_into,
            )  # fmt: skip
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            continue
        x = bounds.lo + z * scale
        x[3] = float(np.clip(np.round(x[3]), max(bounds.lo[3], 1.0), bounds.hi[3]))
        ends[-1] = x.copy()
        c = _cost(window.y - model(x))
        if prior is None:
            total = c
        elif isinstance(prior, GaussianPrior):
            total = c + float(np.sum(np.square(_prior_residual(prior, x))))
        else:
            total = c + (prior.weight * (x[prior.index] - prior.mean)) ** 2
        if np.isfinite(total) and (best is None or total < best_total):
            best_total = total
            best = Fit(x, c, int(window.y.size))
    if best is None:
        raise ValueError("the local model fit failed from every start")
    return replace(best, ends=tuple(ends))


@dataclass(frozen=True)
class Sensitivity:
    """Per-trial Gauss-Newton pieces of a fit at x: `F[b] = J_b^T J_b`, `g[b] = J_b^T r_b`
    (J_b the output's sensitivity to the parameters of x on trial b, r_b = y_b - prediction),
    and sigma^2, the window's mean squared output error floored at the sensor's noise."""

    F: np.ndarray  # (trials, p, p), p = len(x)
    g: np.ndarray  # (trials, p)
    sigma2: float
    # per trial, the score's covariance estimated from the residuals themselves (Newey-West:
    # `sum_l w_l (G_l + G_l^T)`, `G_l = sum_t s(t) s(t-l)^T`, `s(t) = J(t) r(t)`, Bartlett
    # weights `w_l = 1 - l / (lag + 1)`): where the model is not exact the residual is
    # correlated along the trial and `sigma^2 F` understates the error (None: not computed)
    meat: np.ndarray | None = None


def sensitivity(
    x: np.ndarray,
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    sigma: float | None = None,
    hac_lag: int = 0,
) -> Sensitivity:
    """At x; sigma, if given, is the noise level to use instead of the window's residual (a
    planned trial has no residual yet); `hac_lag` > 0: also the residual-based score
    covariance (`Sensitivity.meat`) with that many lags."""
    x = np.asarray(x, dtype=float)
    r, J, kept = _jacobian_entry(x, window, kernel, Ts)
    n = r.size
    p = len(x)
    rr = r.reshape(len(window), -1)
    if "information" not in kept:
        # the same for every ask at this x (the drift test, the stale-k test, the k shown):
        # computed once (the einsum over the window's samples is most of the cost), read-only
        F = np.einsum("bsi,bsj->bij", J, J)
        g = np.einsum("bsi,bs->bi", J, rr)
        F.setflags(write=False)
        g.setflags(write=False)
        kept["information"] = (float(np.einsum("btc,btc->", r, r)), F, g)
    ssr, F, g = kept["information"]
    sigma2 = max(ssr / max(n - p, 1), noise_floor**2)
    if sigma is not None:
        sigma2 = max(float(sigma) ** 2, noise_floor**2)
    meat = None
    if hac_lag > 0 and sigma is None:
        sc = J * rr[..., None]  # the score per sample
        # sum over lags |l| <= hac_lag of w_|l| s(t) s(t-l)^T is s^T W s with W the banded
        # Toeplitz matrix of the Bartlett weights: one product instead of a loop over lags
        meat = np.einsum("bsi,bsj->bij", sc, _bartlett(sc.shape[1], hac_lag) @ sc)
    return Sensitivity(F, g, sigma2, meat)


_JACOBIANS_KEPT = 4  # per window (its fit, a refit's start, ...): a cache, bounded in memory


def _jacobian(
    x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float
) -> tuple[np.ndarray, np.ndarray]:
    """(r, J) at x: the residual `y - prediction` (trials, N, channels) and the output's
    sensitivity to x by central differences (trials, samples, parameters), kept on the window
    (the drift test, the stale-k test and the k shown ask for the same x)."""
    r, J, _ = _jacobian_entry(x, window, kernel, Ts)
    return r, J


def _jacobian_entry(
    x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float
) -> tuple[np.ndarray, np.ndarray, dict]:
    """`_jacobian`'s (r, J) and a dict for what is computed from them (`sensitivity`)."""
    key = (x.tobytes(), np.asarray(kernel, dtype=float).tobytes(), float(Ts))
    hit = window._jacobians.get(key)
    if hit is not None:
        return hit
    model = Predictor(window, kernel, Ts)
    r = window.y - model(x)
    p = len(x)
    h = np.array([1e-4 * max(x[0], 0.05), 1e-4 * max(x[1], 0.2), 1e-4, 0.5, 1e-4][:p])
    cols = []
    for i in range(p):
        e = np.zeros(p)
        e[i] = h[i]
        d = model(x + e) - model(x - e)
        cols.append(d.reshape(len(window), -1) / (2 * h[i]))
    J = np.stack(cols, axis=-1)
    r.setflags(write=False)
    J.setflags(write=False)
    if len(window._jacobians) >= _JACOBIANS_KEPT:
        window._jacobians.pop(next(iter(window._jacobians)))
    entry = window._jacobians[key] = (r, J, {})
    return entry


@lru_cache(maxsize=4)
def _bartlett(samples: int, lag: int) -> np.ndarray:
    """`W[s, t] = 1 - |s - t| / (lag + 1)` within `lag` of the diagonal, else 0 (the
    Newey-West weights as a matrix; lag 0 is the identity)."""
    i = np.arange(samples)
    dist = np.abs(i[:, None] - i[None, :])
    W = np.where(dist <= lag, 1.0 - dist / (lag + 1.0), 0.0)
    W.setflags(write=False)
    return W


def _suffix(a: np.ndarray) -> np.ndarray:
    """Per-trial sums over trials b..last for every b (axis 0)."""
    return np.cumsum(a[::-1], axis=0)[::-1]


def _scaled(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """F scaled to unit diagonal for conditioning, restricted to the parameters the data depend
    on at all, with the scale d and that mask (F[m][:, m] = d Fs d); None where those do not
    determine themselves. A parameter with no information (g on trials without stimulation:
    its sensitivity is exactly zero) trades off with nothing, so leaving it out is exact."""
    d = np.sqrt(np.maximum(np.diag(F), 0.0))
    if not np.all(np.isfinite(F)):
        return None
    m = d > 1e-12 * max(float(d.max()), 1e-300)
    m[:4] |= d[:4] > 0  # only g may be left out; the others are what the fit is about
    d = d[m]
    if d.size == 0 or d.min() <= 0:
        return None
    Fs = F[np.ix_(m, m)] / np.outer(d, d)
    if np.linalg.cond(Fs) > 1e12:
        return None
    return Fs, d, m


def _k_row(F: np.ndarray) -> np.ndarray | None:
    """Row k of F^-1, zero for a parameter left out (None where F does not determine the
    parameters)."""
    scaled = _scaled(F)
    if scaled is None:
        return None
    Fs, d, m = scaled
    row = np.zeros(len(m))
    row[m] = np.linalg.inv(Fs)[2] / (d[2] * d)
    return row


def _scaled_stack(F: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """`_scaled` of every F[b] of a stack (a window's suffix sums), as groups of the b with the
    same parameters left out: (the b, Fs (b, q, q), d (b, q), mask). numpy's linalg runs the
    same LAPACK call on each matrix of a stack as on the matrix alone, so the numbers are
    `_scaled`'s; a window has ~20 suffixes and each call's overhead was most of the cost."""
    F = np.asarray(F, dtype=float)
    d = np.sqrt(np.maximum(np.diagonal(F, axis1=-2, axis2=-1), 0.0))
    finite = np.isfinite(F).all(axis=(-2, -1))
    m = d > 1e-12 * np.maximum(d.max(axis=-1), 1e-300)[:, None]
    m[:, :4] |= d[:, :4] > 0  # only g may be left out; the others are what the fit is about
    groups = []
    live = np.flatnonzero(finite & m.any(axis=-1))
    for key in dict.fromkeys(m[b].tobytes() for b in live):
        mask = np.frombuffer(key, dtype=bool)
        idx = live[(m[live] == mask).all(axis=-1)]
        dm = d[idx][:, mask]
        if not (dm.min(axis=-1) > 0).all():  # as _scaled: d.min() <= 0 determines nothing
            idx, dm = idx[dm.min(axis=-1) > 0], dm[dm.min(axis=-1) > 0]
        if not idx.size:
            continue
        Fs = F[idx][:, mask][:, :, mask] / (dm[:, :, None] * dm[:, None, :])
        ok = ~(np.linalg.cond(Fs) > 1e12)
        if ok.any():
            groups.append((idx[ok], Fs[ok], dm[ok], mask))
    return groups


def _k_rows(F: np.ndarray) -> list[np.ndarray | None]:
    """`_k_row` of every F[b] of a stack, the inverses one call per group (`_scaled_stack`)."""
    rows: list[np.ndarray | None] = [None] * len(F)
    for idx, Fs, d, m in _scaled_stack(F):
        inv_k = np.linalg.inv(Fs)[:, 2] / (d[:, 2:3] * d)
        for b, r in zip(idx.tolist(), inv_k, strict=True):
            row = np.zeros(len(m))
            row[m] = r
            rows[b] = row
    return rows


def k_standard_errors(
    x: np.ndarray,
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    sigma: float | None = None,
    hac_lag: int = 0,
) -> np.ndarray:
    """Standard error of the fitted k [-] from the trials b, b+1, ..., last of the window, for
    every b (entry 0: the whole window), from the fit's Fisher information (Gauss-Newton:
    `sigma^2 (J^T J)^-1`, J the output's sensitivity to the parameters of x at x). The other
    parameters are free (Schur complement), so a k that trades off against the dynamics
    is not reported as precise. sigma^2 is the window's mean squared output error, floored at
    `noise_floor`^2: a noise-free fit is no more precise than the sensor. Infinite where the
    trials do not determine k (e.g. a converged input: y = B r~ for every k). `sigma`: as in
    `sensitivity`. `hac_lag` > 0: the larger of that and the residual-based (Newey-West)
    error, which holds where the residual is not white (a model that is not exact)."""
    return k_standard_errors_of(sensitivity(x, window, kernel, Ts, noise_floor, sigma, hac_lag))


def k_standard_errors_of(s: Sensitivity) -> np.ndarray:
    """`k_standard_errors` from a sensitivity already computed (one per fit and window)."""
    return _k_errors(s, _k_rows(_suffix(s.F)))


def _k_errors(s: Sensitivity, rows: Sequence[np.ndarray | None]) -> np.ndarray:
    """The standard error of k from trials b..last for every b, given each suffix's k row of
    the inverse information (`_k_rows`): white-noise, or the larger Newey-West one."""
    meat = None if s.meat is None else _suffix(s.meat)
    out = np.full(len(rows), np.inf)
    for b, row in enumerate(rows):
        if row is not None and row[2] > 0:
            var = s.sigma2 * row[2]
            if meat is not None:
                var = max(var, float(row @ meat[b] @ row))
            out[b] = np.sqrt(var)
    return out


def k_without_first(
    x: np.ndarray,
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    hac_lag: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """For every j >= 1: the shift of k if the first j trials were dropped (one Gauss-Newton
    step from x on trials j..last: `F_rest^-1 J_rest^T r_rest`), and the standard error of k
    from trials j..last alone (inf where they do not determine it). A drift leaves the oldest
    trials of the memory from another patient; where they carry most of the information about
    k the joint fit is biased, and this shift is what shows it. `hac_lag`: as in
    `k_standard_errors` (the error of trials whose residual is not white)."""
    s = sensitivity(x, window, kernel, Ts, noise_floor, hac_lag=hac_lag)
    g_suf = _suffix(s.g)
    rows = [None, *_k_rows(_suffix(s.F)[1:])]  # dropping no trial is not a candidate
    se = _k_errors(s, rows)
    shift = np.zeros(len(window))
    for j, row in enumerate(rows):
        if row is not None and row[2] > 0:
            shift[j] = float(row @ g_suf[j])
    return shift, se


def change_point_scores(
    x: np.ndarray,
    window: TrialWindow,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
) -> np.ndarray:
    """For every j >= 1: how much refitting trials j..last alone would lower their squared
    error, in units of the noise variance (a score test: one Gauss-Newton step from the joint
    fit x, `g_j^T F_j^-1 g_j / sigma^2` with g_j, F_j summed over trials j..last). Without a
    change of the patient inside the window it is chi-squared with len(x) degrees of freedom; a slow
    drift that no single trial shows (each trial a little off the joint fit) makes it large for
    the split nearest the drift's start. Entry 0 is 0."""
    return change_point_scores_of(sensitivity(x, window, kernel, Ts, noise_floor))


def change_point_scores_of(s: Sensitivity) -> np.ndarray:
    """`change_point_scores` from a sensitivity already computed (one per fit and window)."""
    F_suf, g_suf = _suffix(s.F), _suffix(s.g)
    out = np.zeros(len(F_suf))
    for idx, Fs, d, m in _scaled_stack(F_suf[1:]):
        gs = g_suf[1:][idx][:, m] / d
        sol = np.linalg.solve(Fs, gs[..., None])[..., 0]  # one gesv per matrix, as alone
        for j, a, b in zip(idx.tolist(), gs, sol, strict=True):
            out[j + 1] = float(a @ b) / s.sigma2
    return out
