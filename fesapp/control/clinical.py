"""The clinical mode's estimator (not in the paper): memory that is long while nothing changes
and cut when a change is detected, hysteresis on the bank's selection, and a continuous fit of
the patient's parameters around the selected candidate (`fesapp.control.refine`).

After trial k, with the trials since the last detected change (at most `window`) as memory:
1. Bank residuals `r_i = sum of inc_i over the memory` (paper increments, finite memory).
2. Refinement: least-squares fit of (zeta, omega, k, T), and with `fit_gain` the stimulation's
   effectiveness g (fesapp.control.refine), to memory + trial k, started from the previous
   estimate and the bank's best candidates.
3. Change test (a generalised likelihood ratio in spirit): if the joint fit cannot explain trial
   k, i.e. its mean squared output error on trial k exceeds `change_ratio` times the segment's
   noise level (the lowest mean squared error a joint fit of the segment reached, floored at
   `noise_floor`^2), the patient changed: the memory restarts
   at trial k, the residuals restart from trial k's increments, and the selection is taken
   again without dwell or hysteresis.
4. Selection: the bank's argmin replaces the selected candidate only if it beats it by the
   hysteresis margin (and the dwell has passed), so that a patient between grid points does not
   make the selection chatter.
The controller of trial k+1 is NOILC on the refined model (its reference uses the refined T),
carrying the input over (bumpless); the refined k is shown to the therapist as `k_estimate`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from fesapp.control.noilc import Observer, RiccatiGains, riccati_gains
from fesapp.control.plant import CandidateParams, Plant, candidate_plant
from fesapp.control.refine import (
    FitBounds,
    Prior,
    TrialWindow,
    change_point_scores_of,
    cost,
    fit,
    k_standard_errors,
    k_standard_errors_of,
    k_without_first,
    sensitivity,
)
from fesapp.control.switching import Selection, argmin_lowest

if TYPE_CHECKING:
    from fesapp.control.engine import EmmilcEngine

# EngineConfig.noise_floor's default: below this RMS output error per sample (0.3 degrees) the
# change test does not fire and no standard error shrinks (the simulated arm; rigs set more).
NOISE_FLOOR_RAD = 0.005
ANCHOR = 5  # trials kept from the start of each segment (see _bounded)
STARTS = 3  # bank candidates (best distinct dynamics) the fit starts from, besides the estimate
# The k shown is flagged uncertain when its standard error exceeds this (about +-0.1 at 95%, the
# suite's tolerance) or when the fit ran to its bound (a bound is not a measurement).
K_SE_MAX = 0.05
# Oldest trials are stale for k (see ClinicalState._stale_start) when dropping them moves k by
# more than STALE_Z standard errors and by more than STALE_K; at most STALE_PASSES cuts a trial.
STALE_Z, STALE_K, STALE_PASSES = 3.0, 0.02, 2
# Drift test (ClinicalState._drift_cut): at least DRIFT_KEEP trials stay after a cut.
DRIFT_KEEP = 3
# The range of the stimulation's effectiveness g the fit allows (fit_gain): the ramp calibrates
# the map to g = 1, and neither its error nor a session's fatigue is a factor of 3.
GAIN_BOUNDS = (0.3, 3.0)
# The prior on g at each trial's fit: centred on the last estimate with this spread, i.e. g
# walks by about this much per trial unless the data say more. Without it g also absorbs
# a little of everything else the fit gets wrong (0.5 % of g for a few samples of T).
GAIN_STEP_SD = 0.02


def check_observer(plants: list[Plant], O: np.ndarray) -> None:
    """Refuse an observer gain that makes `A + O C` unstable for some candidate: within a trial
    the state estimate would diverge (overflow) instead of following the arm."""
    for p in plants:
        rho = float(np.max(np.abs(np.linalg.eigvals(p.A + O @ p.C))))
        if not rho < 1.0:
            raise ValueError(
                f"observer gain O = {O.ravel().tolist()} makes the observer unstable "
                f"(spectral radius {rho:.3g} >= 1) for some candidate; use a smaller gain"
            )


@dataclass(frozen=True)
class KReport:
    """The patient's k as shown to the therapist, with what the data say about it."""

    k: float | None = None  # the fitted k (None without a fit)
    se: float | None = None  # its standard error from the fit's Fisher information
    at_bound: bool = False  # the fit ran to its bound: a bound, not a measurement
    # the newest trial b such that trials b..k still determine k to K_SE_MAX: how old the
    # information behind the k shown is (None: the trials do not determine it at all)
    measured_trial: int | None = None
    # the memory's oldest trials disagree with the rest about k and no refit settles it
    disputed: bool = False
    check_trial: int | None = None  # the check trial this k was measured on (if one)

    @property
    def uncertain(self) -> bool | None:
        if self.se is None:
            return None
        return self.at_bound or self.disputed or not self.se <= K_SE_MAX


@dataclass(frozen=True)
class ClinicalStep:
    residuals: np.ndarray
    selection: Selection
    estimate: CandidateParams | None
    change: bool
    memory: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, int], ...]  # u, y, increments, trial
    level: float  # mean squared output error per sample of the segment's best joint fit
    report: KReport = KReport()
    checked: KReport | None = None  # k as the segment's last check trial measured it
    gain: float = 1.0  # the stimulation's effectiveness g (1: not fitted, the map as calibrated)


class ClinicalState:
    """The clinical estimator's memory across trials (owned by one EmmilcEngine)."""

    def __init__(self, engine: EmmilcEngine) -> None:
        self.engine = engine
        c = engine.config
        self.window = c.window or 10**9
        self.memory: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, int], ...] = ()
        self.estimate: CandidateParams | None = None
        self.level = float("inf")
        self.report: KReport | None = None
        self.checked: KReport | None = None
        cands = engine.bank.candidates
        lo = [min(getattr(p, a) for p in cands) for a in ("zeta", "omega", "k", "T")]
        hi = [max(getattr(p, a) for p in cands) for a in ("zeta", "omega", "k", "T")]
        self.bounds = FitBounds.around(lo, hi, c.N)
        self.gain = 1.0
        if c.fit_gain:
            self.bounds = self.bounds.with_gain(*GAIN_BOUNDS)
        self._controllers: dict[tuple, tuple[RiccatiGains, Observer]] = {}

    def controller(self, params: CandidateParams) -> tuple[RiccatiGains, Observer]:
        """NOILC gains and observer of a refined model (the last few are kept)."""
        key = params.dynamics
        if key not in self._controllers:
            c = self.engine.config
            plant = candidate_plant(*key, c.Ts, c.channels)
            if len(self._controllers) >= 8:
                self._controllers.pop(next(iter(self._controllers)))
            self._controllers[key] = (
                riccati_gains(plant, c.N, c.Q),
                Observer(plant, c.N, self.engine._O),
            )
        return self._controllers[key]

    def _starts(self, residuals: np.ndarray, q: int, keep_estimate: bool) -> list[np.ndarray]:
        bank = self.engine.bank
        starts = []
        if keep_estimate and self.estimate is not None:
            # Warm start, plus the selected candidate as a second opinion against a local
            # minimum (the bank's argmin moves to the right region when the estimate is stuck).
            return [self.vec(self.estimate), self.vec(bank[q])]
        seen: set[int] = set()
        for i in [q, *np.argsort(residuals, kind="stable")[: 4 * STARTS]]:
            d = int(bank.dyn_index[i])
            if d in seen:
                continue
            seen.add(d)
            starts.append(self.vec(bank[int(i)]))
            if len(seen) >= STARTS:
                break
        return starts

    def _fit(self, memory, residuals, q, keep_estimate, extra=None):
        c = self.engine.config
        window = TrialWindow([m[0] for m in memory], [m[1] for m in memory])
        if not c.refine:
            return None, window
        starts = self._starts(residuals, q, keep_estimate)
        if extra is not None:
            starts = [extra, *starts]
        prior = None
        if len(self.bounds.lo) > 4:
            level = self.level if np.isfinite(self.level) else 0.0
            sigma = np.sqrt(max(level, c.noise_floor**2))  # the segment's noise level
            prior = Prior(4, self.gain, sigma / GAIN_STEP_SD)
        return fit(starts, window, self.engine.kernel, c.Ts, self.bounds, prior=prior), window

    def _stale_start(self, memory, result, window):
        """Where the oldest trials of the memory carry k's information but disagree with the
        rest about it (a drift: they are from the patient of some trials ago), the segment
        restarts after them. Returns (trials to drop, the start for the refit, the standard
        error of k from the rest) or (0, None, inf).
        Only where the remaining trials determine k themselves, so the informative first trials
        after a step are never dropped for converged ones (which cannot contradict them)."""
        c = self.engine.config
        kernel = self.engine.kernel
        shift, se = k_without_first(result.params, window, kernel, c.Ts, c.noise_floor)
        ratio = np.abs(shift) / se
        ok = (ratio > STALE_Z) & (np.abs(shift) > STALE_K) & (se <= K_SE_MAX)
        if not ok.any():
            return 0, None, np.inf
        j = int(np.argmax(np.where(ok, ratio, -1.0)))
        x0 = result.params.copy()
        x0[2] = np.clip(x0[2] + shift[j], self.bounds.lo[2], self.bounds.hi[2])
        return j, x0, float(se[j])

    def _k_report(self, memory, result, window, q, change: bool) -> tuple[KReport, bool]:
        """k from the trials that agree about it: where the memory's oldest trials are stale
        for k (a drift), k is refitted without them. Only the number shown: the controller
        keeps the fit of the whole memory (its tracking does not depend on k being right)."""
        c = self.engine.config
        cut = disputed = False
        for _ in range(0 if change else STALE_PASSES):
            if len(memory) < 3:
                break
            drop, x0, se_rest = self._stale_start(memory, result, window)
            if not drop:
                break
            rest = memory[drop:]
            residuals = np.sum([m[2] for m in rest], axis=0)
            refit, rest_window = self._fit(rest, residuals, q, True, extra=x0)
            if abs(refit.params[2] - x0[2]) > max(STALE_Z * se_rest, STALE_K):
                # the refit does not land where the linearisation said: the fit is not in the
                # region where its own error estimate means anything; the k is in dispute
                disputed = True
                break
            memory, result, window, cut = rest, refit, rest_window, True
        kk = float(result.params[2])
        se = k_standard_errors(result.params, window, self.engine.kernel, c.Ts, c.noise_floor)
        ok = np.flatnonzero(se <= K_SE_MAX)
        lo, hi = self.bounds.lo[2], self.bounds.hi[2]
        report = KReport(
            k=kk,
            se=float(se[0]),
            at_bound=bool(min(kk - lo, hi - kk) <= 0.005 * (hi - lo)),
            measured_trial=int(memory[ok[-1]][3]) if ok.size else None,
            disputed=disputed,
        )
        return report, cut

    def step(
        self, k: int, u: np.ndarray, y: np.ndarray, inc: np.ndarray, check: bool = False
    ) -> ClinicalStep:
        if check and self.estimate is not None:
            from fesapp.control.checks import measure

            return measure(self, k, u, y)
        c = self.engine.config
        previous = self.engine.selection
        memory = _bounded((*self.memory, (u, y, inc, k)), self.window)
        residuals = np.sum([m[2] for m in memory], axis=0)
        q_prev = argmin_lowest(residuals) if previous is None else previous.q
        result, window = self._fit(memory, residuals, q_prev, keep_estimate=True)
        change, level = False, self.level
        if c.change_ratio is not None and len(memory) > 1:
            x = self.vec(self.engine.bank[q_prev]) if result is None else result.params
            per_trial = _per_trial_cost(x, window, self.engine.kernel, c.Ts) / y.size
            floor = c.noise_floor**2
            bad = per_trial > c.change_ratio * max(level, floor)
            change = bool(bad[-1])
            if not change and bad.any():
                # older trials the joint fit cannot explain (a drift, or a change detected
                # late): the segment restarts after the last of them
                last_bad = int(np.flatnonzero(bad)[-1])
                memory = memory[last_bad + 1 :]
                residuals = np.sum([m[2] for m in memory], axis=0)
                result, window = self._fit(memory, residuals, q_prev, keep_estimate=True)
                x = result.params if result is not None else x
                per_trial = _per_trial_cost(x, window, self.engine.kernel, c.Ts) / y.size
                level = float("inf") if len(memory) < 2 else level
            drift = c.drift_score is not None and result is not None
            if not change and drift and len(memory) >= 2 * DRIFT_KEEP:
                cut = self._drift_cut(result, window)
                if cut:
                    # a drift: the trials before the split are of an earlier patient
                    memory = memory[cut:]
                    residuals = np.sum([m[2] for m in memory], axis=0)
                    result, window = self._fit(memory, residuals, q_prev, keep_estimate=True)
                    per_trial = _per_trial_cost(result.params, window, self.engine.kernel, c.Ts)
                    per_trial = per_trial / y.size
            if not change and len(memory) > 1:
                # the segment's noise level: the best mean squared error a joint fit reached
                level = min(level, float(np.mean(per_trial)))
        if change:
            level = float("inf")
            memory = ((u, y, inc, k),)
            residuals = inc.copy()
            result, window = self._fit(memory, residuals, argmin_lowest(residuals), False)
        selection = self._select(k, residuals, previous, force=change)
        estimate, report, gain = None, KReport(), self.gain
        if result is not None:
            z, w, kk, T = result.params[:4]
            estimate = CandidateParams(float(z), float(w), float(kk), int(T))
            if len(result.params) > 4:
                gain = float(result.params[4])
            if not change and _same_model(self.estimate, estimate):
                estimate = self.estimate  # keep the controller (and the k shown) steady
                gain = self.gain if abs(gain - self.gain) <= 0.005 * self.gain else gain
            report, cut = self._k_report(memory, result, window, q_prev, change)
            prev = self.report.k if self.report is not None else None
            if not cut:
                report = replace(report, k=float(estimate.k))
            elif prev is not None and abs(report.k - prev) <= 0.005:
                report = replace(report, k=prev)  # the number shown stays steady
        checked = self.checked
        if change:
            checked = None
        elif checked is not None and (
            report.measured_trial is None or report.measured_trial < checked.check_trial
        ):
            report = checked  # the newest measurement of k is the last check trial's
        return ClinicalStep(
            residuals, selection, estimate, change, memory, level, report, checked, gain
        )

    def _drift_cut(self, result, window) -> int:
        """Where the memory holds a slow drift (each trial only a little off the joint fit, so
        the change test does not fire, but together they pull the fit towards the patient of
        some trials ago): the split j at which refitting trials j..last alone would lower their
        error by more than `drift_score` noise variances (refine.change_point_scores), else 0.
        At least DRIFT_KEEP trials stay. With `drift_guard` (a rig) they must also determine k
        themselves (standard error within K_SE_MAX): the score test assumes white noise, and a
        rig's mismatch with the model is not (it repeats from trial to trial), so converged
        trials can score high; a cut there leaves trials that every k explains (y = B r~) and
        the refit wanders (on the mock rig: k 0.04 and T 4 s for a patient of 0.5 and 3.2 s,
        and a 10-degree error on the next trial). In simulation the premise holds, and there
        the cuts that help most leave trials with a standard error of k of 0.1-0.5."""
        c = self.engine.config
        s = sensitivity(result.params, window, self.engine.kernel, c.Ts, c.noise_floor)
        scores = change_point_scores_of(s)
        scores[len(scores) - DRIFT_KEEP + 1 :] = 0.0
        if c.drift_guard:  # the same sensitivity: the same fit and window
            scores[~(k_standard_errors_of(s) <= K_SE_MAX)] = 0.0
        j = int(np.argmax(scores))
        return j if scores[j] > c.drift_score else 0

    def _select(self, k: int, r: np.ndarray, previous: Selection | None, force: bool) -> Selection:
        q_f = argmin_lowest(r)
        if previous is None:
            return Selection(k, q_f, q_f, switched=False, last_switch=k)
        q = previous.q
        margin_ok = r[q_f] < (1.0 - self.engine.config.hysteresis) * r[q]
        dwell_ok = k - previous.last_switch >= self.engine.config.dwell
        if q_f != q and (force or (margin_ok and dwell_ok)):
            return Selection(k, q_f, q_f, switched=True, last_switch=k)
        return Selection(k, q_f, q, switched=False, last_switch=previous.last_switch)

    def commit(self, step: ClinicalStep) -> None:
        self.memory = step.memory
        self.estimate = step.estimate
        self.level = step.level
        self.report = step.report
        self.checked = step.checked
        self.gain = step.gain

    def vec(self, p: CandidateParams) -> np.ndarray:
        """The fit's parameter vector of a candidate: (zeta, omega, k, T), and the current g
        where g is fitted."""
        x = [p.zeta, p.omega, p.k, float(p.T)]
        return np.array([*x, self.gain] if len(self.bounds.lo) > 4 else x)


def _bounded(memory: tuple, window: int) -> tuple:
    """The segment's first ANCHOR trials and its last `window`: right after a change the input
    is far from converged, and those trials are what separates k from the dynamics (with a
    converged input every model explains the data about equally); the recent ones follow drift."""
    if len(memory) <= ANCHOR + window:
        return memory
    return (*memory[:ANCHOR], *memory[-window:])


def _same_model(a: CandidateParams | None, b: CandidateParams) -> bool:
    """Within the fit's resolution: 0.5% in zeta and omega, 0.005 in k, the same T."""
    if a is None:
        return False
    return (
        abs(a.zeta - b.zeta) <= 0.005 * a.zeta
        and abs(a.omega - b.omega) <= 0.005 * a.omega
        and abs(a.k - b.k) <= 0.005
        and a.T == b.T
    )


def _per_trial_cost(x: np.ndarray, window: TrialWindow, kernel: np.ndarray, Ts: float):
    from fesapp.control.refine import predict

    r = window.y - predict(x, window, kernel, Ts)
    return np.einsum("btc,btc->b", r, r)


__all__ = ["ClinicalState", "check_observer", "cost"]
