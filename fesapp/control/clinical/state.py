"""`ClinicalState`: the clinical estimator's memory across trials and its step after a trial
(the numbered steps of fesapp.control.clinical, in order)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.clinical.change import drift_split, trial_errors, unexplained_trials
from fesapp.control.clinical.checks import (
    check_k,
    contested,
    pair_se,
    predicted_check_se,
    weigh,
)
from fesapp.control.clinical.config import ClinicalConfig
from fesapp.control.clinical.drift import (
    Anchor,
    drift_prior,
    drift_rate,
    posterior_k_se,
    prior_root,
)
from fesapp.control.clinical.estimate import ClinicalStep, KReport, Trial
from fesapp.control.clinical.fit import gain_prior, refined_model, start_candidates
from fesapp.control.clinical.k_shown import aged, consistent_k, k_report, measured, stale_start
from fesapp.control.clinical.memory import bounded_memory, segment_residuals
from fesapp.control.clinical.selection import select_with_hysteresis
from fesapp.control.noilc import (
    Observer,
    RiccatiGains,
    delayed_observer_gain,
    delayed_plant,
    riccati_gains,
)
from fesapp.control.plant import CandidateParams, candidate_plant
from fesapp.control.refine import (
    Fit,
    FitBounds,
    GaussianPrior,
    TrialWindow,
    cost,
    fit,
    sensitivity,
    trial_costs,
)
from fesapp.control.switching import Selection, argmin_lowest

CONTROLLERS_KEPT = 8  # refined models whose NOILC gains are cached (a cache, not the algorithm)
# step 3: a neighbour delay's fit is spared where its lower bound (`_delay_start`) clears what it
# must beat by this many delay margins: slack for what the bound leaves out (T's rounding, the
# g prior, a dropped trial), and for a delay between two samples, where a fit spared changes
# the next fit's start and so the path (suite: with 1 margin delay_25_paper's path changed,
# with 2 its figures stay within 0.002)
BOUND_SLACK = 2.0


@dataclass(frozen=True)
class Segment:
    """The memory with what steps 2-3 computed on it: residuals r_i, the joint fit (None
    without refine) and the fit's window of trials."""

    memory: tuple[Trial, ...]
    residuals: np.ndarray
    fit: Fit | None
    window: TrialWindow


def within_resolution(a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
    """Two parameter vectors theta (zeta, omega, k, T[, g]) the same model to the fit's
    resolution (fit.same_model's test, and g's): zeta, omega and g within `resolution` of a's,
    k within `resolution`, the same T."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    rel = [0, 1] + ([4] if len(a) > 4 else [])
    return bool(
        len(a) == len(b)
        and all(abs(a[i] - b[i]) <= resolution * abs(a[i]) for i in rel)
        and abs(a[2] - b[2]) <= resolution
        and a[3] == b[3]
    )


class ClinicalState:
    """The clinical estimator's memory across trials (one per EmmilcEngine in clinical mode).

    Everything it needs from the engine is passed in: the bank, the trial's N and Ts, the
    motion kernel r~, the NOILC weight Q, the paper's dwell and the observer gain O."""

    def __init__(
        self,
        config: ClinicalConfig,
        bank: CandidateBank,
        *,
        N: int,
        Ts: float,
        kernel: np.ndarray,
        Q: float,
        dwell: int,
        O: np.ndarray | None,
    ) -> None:
        self.config, self.bank = config, bank
        self.N, self.Ts, self.kernel, self.Q, self.dwell, self.O = N, Ts, kernel, Q, dwell, O
        self.window = config.window or 10**9
        self.memory: tuple[Trial, ...] = ()
        self.estimate: CandidateParams | None = None
        self.level = float("inf")
        self.report: KReport | None = None
        self.checked: KReport | None = None
        cands = bank.candidates
        lo = [min(getattr(p, a) for p in cands) for a in ("zeta", "omega", "k", "T")]
        hi = [max(getattr(p, a) for p in cands) for a in ("zeta", "omega", "k", "T")]
        self.bounds = FitBounds.around(lo, hi, N)
        self.gain = 1.0
        if config.fit_gain:
            self.bounds = self.bounds.with_gain(*config.gain_bounds)
        self._controllers: dict[tuple, tuple[RiccatiGains, Observer]] = {}
        # the input delay [samples] of the model (step 3): the committed one, and the one the
        # step in progress works with
        self.delay, self.delay_lo, self.delay_hi = config.delay_range(Ts)
        self._delay = self.delay
        self._stimulated = 0  # trials with stimulation so far (the delay's information)
        self._scan_next = True  # the next step tries every delay (start, or after a change)
        # the last committed step's fits at the delays it tried (warm starts, `_delay_start`),
        # and those of the step in progress
        self._delay_fits: dict[int, np.ndarray] = {}
        self._tried: dict[int, np.ndarray] = {}
        # the trials each of those fits explains (`_delay_start`'s bound), committed and in progress
        self._delay_fits_on: dict[int, tuple[Trial, ...]] = {}
        self._tried_on: dict[int, tuple[Trial, ...]] = {}
        self._second: tuple[int, int, np.ndarray] | None = None  # (q, d, where it ended)
        # step 10 in a drift: the segment's first trial and its fit, the drift per trial
        self._anchor: Anchor | None = None
        self._drift_rate: np.ndarray | None = None
        # step 10: the last confident k, the newest trial of its data and whether the change
        # test fired since (consistent_k)
        self._confident: tuple[KReport, int, bool] | None = None

    @property
    def k_bounds(self) -> tuple[float, float]:
        return float(self.bounds.lo[2]), float(self.bounds.hi[2])

    def controller(self, params: CandidateParams, delay: int = 0) -> tuple[RiccatiGains, Observer]:
        """NOILC gains and observer of a refined model with an input delay of `delay` samples
        (the last few are kept)."""
        key = (*params.dynamics, int(delay))
        if key not in self._controllers:
            plant = candidate_plant(*params.dynamics, self.Ts, len(self.kernel))
            O = delayed_observer_gain(self.O, plant, delay)
            plant = delayed_plant(plant, delay)
            if len(self._controllers) >= CONTROLLERS_KEPT:
                self._controllers.pop(next(iter(self._controllers)))
            self._controllers[key] = (
                riccati_gains(plant, self.N, self.Q),
                Observer(plant, self.N, O),
            )
        return self._controllers[key]

    def vec(self, p: CandidateParams, gain: float | None = None) -> np.ndarray:
        """The fit's parameter vector theta of a candidate: (zeta, omega, k, T), and g (the
        current one unless given) where g is fitted."""
        x = [p.zeta, p.omega, p.k, float(p.T)]
        g = self.gain if gain is None else gain
        return np.array([*x, g] if len(self.bounds.lo) > 4 else x)

    # -- the step after trial k ---------------------------------------------------------------

    def step(
        self,
        k: int,
        u: np.ndarray,
        y: np.ndarray,
        inc: np.ndarray,
        previous: Selection | None,
        check: bool = False,
        stimulated: bool | None = None,
    ) -> ClinicalStep:
        """Steps 1-10 after trial k (step 0 where trial k was a check trial); `previous` is the
        selection after trial k-1; `stimulated`: whether trial k stimulated (None: any non-zero
        u). Nothing is changed until `commit`."""
        self._delay = self.delay
        self._tried, self._tried_on = {}, {}
        now = bool(np.any(u)) if stimulated is None else bool(stimulated)
        if check and self.estimate is not None:
            return self._check_step(k, u, y, previous, now)
        memory = bounded_memory(
            (*self.memory, Trial(u, y, inc, k)), self.window, self.config.anchor
        )
        q = argmin_lowest(segment_residuals(memory)) if previous is None else previous.q
        stimulated = self._stimulated + int(now)
        seg = self._segment(memory, q, second=self._second_start(q))  # steps 1-3
        main = seg
        scanned = False
        if seg.fit is not None and self.delay_hi > self.delay_lo and stimulated:
            full = self._scan_next or stimulated <= self.config.delay_scan_trials
            seg = self._delay_fit(seg, full)
            scanned = True
        change, seg, level = self._tests(seg, q)  # steps 4-6
        if change:  # step 7
            seg, level = self._segment(memory[-1:], None, keep_estimate=False), float("inf")
        c = self.config
        selection = select_with_hysteresis(
            k, seg.residuals, previous, c.hysteresis, self.dwell, force=change
        )  # step 8
        estimate, gain = None, self.gain
        if seg.fit is not None:  # step 9
            estimate, gain = refined_model(
                seg.fit.params, self.estimate, self.gain, change, c.resolution
            )
        anchor, rate = self._anchor_of(seg, k)
        report, checked, confident = self._k_shown(
            seg, q, change, estimate, k, anchor, rate
        )  # step 10
        # the second opinion's end (the main fit's second start where it had a previous
        # estimate: [estimate, candidate q]) is the next step's start while nothing else moved
        ends = () if main.fit is None or self.estimate is None else main.fit.ends
        kept = not change and seg.memory is main.memory and self._delay == self.delay
        # (one end: the second opinion was where the estimate is, and ends where it ends)
        kept = kept and len(ends) > 0 and ends[-1] is not None
        second = (q, self.delay, ends[-1]) if kept else None
        return ClinicalStep(
            seg.residuals, selection, estimate, change, seg.memory, level, report, checked, gain,
            delay=self._delay, stimulated=stimulated,
            scan_next=change or (self._scan_next and not scanned),
            delay_fits={} if change else (self._tried if scanned else self._delay_fits),
            delay_fits_on={} if change else (self._tried_on if scanned else self._delay_fits_on),
            second_opinion=second, anchor=anchor, drift_rate=rate, confident=confident,
        )  # fmt: skip

    def _anchor_of(self, seg: Segment, k: int) -> tuple[Anchor | None, np.ndarray | None]:
        """Step 10 in a drift: (the anchor, the drift per trial) after trial k. A segment of one
        trial (a change, or a cut to the newest trial) is a new anchor: its fit alone and that
        fit's information; the drift is measured against the last anchor (`drift_rate`)."""
        c = self.config
        if c.drift_gap is None or seg.fit is None:
            return None, None
        if len(seg.memory) != 1 or seg.memory[0].k != k:
            return self._anchor, self._drift_rate
        x = seg.fit.params
        s = sensitivity(x, seg.window, self.kernel, self.Ts, c.noise_floor)
        anchor = Anchor(k, x.copy(), s.F[0] / s.sigma2)
        floor = c.resolution * np.maximum(np.abs(x), 1.0)
        return anchor, drift_rate(self._anchor, anchor, c.drift_gap, floor)

    def _drift_k(
        self, seg: Segment, k: int, anchor: Anchor | None, rate: np.ndarray | None
    ) -> KReport | None:
        """Step 10 in a drift (clinical.drift): within `drift_gap` trials of the anchor, the
        newest trial fitted with the anchor's fit as a prior widened by the drift since; k's
        standard error the posterior's. None where there is no drift."""
        c = self.config
        if anchor is None or rate is None or not 1 <= k - anchor.trial <= c.drift_gap:
            return None
        newer = [m for m in seg.memory[-1:] if m.k > anchor.trial]
        if not newer or len(anchor.params) != len(seg.fit.params):
            return None
        information = drift_prior(anchor, rate, k - anchor.trial)
        sigma2 = max(self.level if np.isfinite(self.level) else 0.0, c.noise_floor**2)
        window = TrialWindow([m.u for m in newer], [m.y for m in newer], self._delay)
        prior = GaussianPrior(anchor.params, prior_root(information, np.sqrt(sigma2)))
        f = fit(
            [anchor.params, seg.fit.params], window, self.kernel, self.Ts, self.bounds, prior=prior
        )
        s = sensitivity(f.params, window, self.kernel, self.Ts, c.noise_floor)
        se = posterior_k_se(s.F.sum(axis=0), max(s.sigma2, sigma2), information)
        kk = float(f.params[2])
        lo, hi = self.k_bounds
        return KReport(
            k=kk,
            se=se,
            at_bound=bool(min(kk - lo, hi - kk) <= c.resolution * (hi - lo)),
            measured_trial=k if se <= c.k_se_max else None,
            se_max=c.k_se_max,
        )

    def _delay_fit(self, seg: Segment, full: bool) -> Segment:
        """Step 3, the input delay d: the memory refitted at other whole delays (all of the
        range on the first trials with stimulation and after a change, else the neighbours of
        the current one), each warm-started (`_delay_start`: from the fit at the current d or
        the last trial's fit at d) and spared where its lower bound says it cannot win; another
        d is taken where it explains the memory better by more than `delay_margin` noise
        variances. The fit absorbs a wrong delay in a longer T and a lower omega, so only the
        residual over whole fits tells the delays apart."""
        c, d0 = self.config, self._delay
        if full:
            others = [d for d in range(self.delay_lo, self.delay_hi + 1) if d != d0]
        else:
            others = [d for d in (d0 - 1, d0 + 1) if self.delay_lo <= d <= self.delay_hi]
        sigma2 = max(self.level if np.isfinite(self.level) else 0.0, c.noise_floor**2)
        margin = c.delay_margin * sigma2
        best, best_cost = seg, seg.fit.cost
        tried, tried_on = {d0: seg.fit.params}, {d0: seg.memory}
        for d in others:
            self._delay = d
            start, bound = self._delay_start(seg, d)
            threshold = best_cost - (margin if best is seg else 0.0)  # what d must beat
            if bound is not None and bound >= threshold + BOUND_SLACK * margin:
                # the fit at d cannot beat it: its cost is at least `bound` (with slack for
                # T's rounding, the g prior, a dropped trial); the last fit at d stays the
                # next step's start, with the trials it explains
                tried[d], tried_on[d] = start, self._delay_fits_on[d]
                continue
            trial = self._segment(seg.memory, None, extra=start, starts_only_extra=True)
            tried[d], tried_on[d] = trial.fit.params, seg.memory
            if trial.fit.cost < threshold:
                best, best_cost, d_best = trial, trial.fit.cost, d
        self._delay = d0 if best is seg else d_best
        if best is not seg:
            # a fit from the bank's starts too at the new delay (the warm start absorbed the old)
            again = self._segment(seg.memory, None, extra=best.fit.params)
            if again.fit.cost < best.fit.cost:
                best = again
            tried[d_best] = best.fit.params
        self._tried, self._tried_on = tried, tried_on
        return best

    def _second_start(self, q: int) -> np.ndarray | None:
        """Where the second opinion of the joint fit starts (step 3): candidate q, or, while q
        stays selected and the segment and the delay stay, where it ended after the last
        trial: the same basin with one trial more, reached in a few iterations instead of
        from the grid point each time. A new q (the bank points elsewhere), a change, a cut
        or another delay start it from the candidate again."""
        if self._second is None or self._second[:2] != (q, self.delay):
            return None
        return self._second[2]

    def _delay_start(self, seg: Segment, d: int) -> tuple[np.ndarray, float | None]:
        """The start of the fit at delay d (step 3): the fit at the current delay or the last
        trial's fit at d (a neighbour's, or a scan's on the first trials: none after a change)
        where that explains the memory at d better. With one trial more, that one is usually
        nearer the optimum at d (the delay shifts T and omega by more than a trial moves them),
        so the fit needs fewer iterations.

        And a lower bound on what the fit from that last fit can reach (None: none known).
        The last fit at d was the optimum at d on the trials it explains; every fit of a memory
        that holds those trials costs at least as much on them, so their cost at the last fit
        bounds the new fit's cost from below (a fit that starts in the same basin: where the
        last fit is the better start). Once the delay is known the neighbours' fits are far
        above it (reach3: 8-18 margins), and this bound, from the one prediction the start
        needed anyway, spares most of their fits, about half of a step's cost (and of a scan's
        on its second and third trial, most d being far off by then). The sliding
        memory's dropped trial (at most one) makes it approximate: one trial's removal from a
        converged fit lowers its cost by a few noise variances, inside the slack
        (BOUND_SLACK). Where two delays explain the memory about equally (a delay between two
        samples) the bound stays near the threshold and the fits are done."""
        x0 = seg.fit.params
        prev = self._delay_fits.get(d)
        if prev is None or len(prev) != len(x0):
            return x0, None
        window = TrialWindow([m.u for m in seg.memory], [m.y for m in seg.memory], d)
        cost_prev, per_trial = trial_costs(prev, window, self.kernel, self.Ts)
        if not cost_prev < cost(x0, window, self.kernel, self.Ts):
            return x0, None
        on = {id(m) for m in self._delay_fits_on.get(d, ())}
        held = [id(m) in on for m in seg.memory]
        if not on or len(on) - sum(held) > 1:
            return prev, None
        return prev, float(per_trial[np.array(held)].sum())

    def _segment(
        self,
        memory: tuple[Trial, ...],
        q: int | None,
        keep_estimate: bool = True,
        extra: np.ndarray | None = None,
        starts_only_extra: bool = False,
        second: np.ndarray | None = None,
    ) -> Segment:
        """Steps 2-3 on `memory`: residuals, and the joint fit started from the previous
        estimate and candidate q (`keep_estimate`), else from the bank's best distinct
        dynamics; `extra`: one more start, tried first; `second`: the second opinion's start
        instead of candidate q (`_second_start`)."""
        c = self.config
        residuals = segment_residuals(memory)
        window = TrialWindow([m.u for m in memory], [m.y for m in memory], self._delay)
        if not c.refine:
            return Segment(memory, residuals, None, window)
        if q is None:
            q = argmin_lowest(residuals)
        if keep_estimate and self.estimate is not None:
            # Warm start, plus the selected candidate as a second opinion against a local
            # minimum (the bank's argmin moves to the right region when the estimate is stuck).
            start = self.vec(self.estimate)
            if second is None:
                starts = [start, self.vec(self.bank[q])]
            elif within_resolution(start, second, c.resolution):
                # the second opinion would start where the estimate is (its last end, within
                # the fit's resolution): the same basin, so the same optimum to the solver's
                # tolerance (reach3: costs 1e-7 apart) at the price of a second fit, about
                # half of a steady step's; it is an opinion again once the two part, and
                # from candidate q once q moves (`_second_start`)
                starts = [start]
            else:
                starts = [start, second]
        else:
            best = start_candidates(residuals, q, self.bank.dyn_index, c.starts)
            starts = [self.vec(self.bank[i]) for i in best]
        if extra is not None:
            starts = [extra] if starts_only_extra else [extra, *starts]
        prior = None
        if c.fit_gain:
            prior = gain_prior(self.level, c.noise_floor, self.gain, c.gain_step_sd)
        return Segment(
            memory,
            residuals,
            fit(starts, window, self.kernel, self.Ts, self.bounds, prior=prior),
            window,
        )

    def _tests(self, seg: Segment, q: int) -> tuple[bool, Segment, float]:
        """Steps 4-6: (the change test fired on the newest trial, the segment after the
        late-change and drift cuts, the segment's noise level)."""
        c, level = self.config, self.level
        if c.change_ratio is None or len(seg.memory) <= 1:
            return False, seg, level
        x = self.vec(self.bank[q]) if seg.fit is None else seg.fit.params
        errors = trial_errors(x, seg.window, self.kernel, self.Ts)
        bad = unexplained_trials(errors, c.change_ratio, level, c.noise_floor)
        if bad[-1]:  # step 4: the patient changed
            return True, seg, level
        if bad.any():
            # step 5: older trials the joint fit cannot explain (a drift, or a change detected
            # late): the segment restarts after the last of them
            seg = self._segment(seg.memory[int(np.flatnonzero(bad)[-1]) + 1 :], q)
            x = seg.fit.params if seg.fit is not None else x
            errors = trial_errors(x, seg.window, self.kernel, self.Ts)
            level = float("inf") if len(seg.memory) < 2 else level
        if (
            c.drift_score is not None
            and seg.fit is not None
            and len(seg.memory) >= 2 * c.drift_keep
        ):
            cut = drift_split(
                seg.fit.params, seg.window, self.kernel, self.Ts, c.noise_floor,
                c.drift_score, c.drift_keep, c.drift_guard, c.k_se_max, c.hac_lag,
            )  # fmt: skip
            if cut:  # step 5: a drift, the trials before the split are of an earlier patient
                seg = self._segment(seg.memory[cut:], q)
                errors = trial_errors(seg.fit.params, seg.window, self.kernel, self.Ts)
        if len(seg.memory) > 1:
            # step 6: the segment's noise level, the best mean squared error a joint fit reached
            level = min(level, float(np.mean(errors)))
        return False, seg, level

    def _k_shown(
        self,
        seg: Segment,
        q: int,
        change: bool,
        estimate: CandidateParams | None,
        k: int = 0,
        anchor: Anchor | None = None,
        rate: np.ndarray | None = None,
    ) -> tuple[KReport, KReport | None, tuple[KReport, int, bool] | None]:
        """Step 10: (the k shown, the last check's k kept, the last confident k with the newest
        trial of its data). k from the trials that agree about it; the controller keeps the fit
        of the whole memory (its tracking does not depend on k being right). The newest
        measurement of k may be the last check trial's. An uncertain k that agrees with the
        last confident one, from other trials, is combined with it (`consistent_k`); the k
        shown's error then grows with the trials since its measurement (`aged`)."""
        c = self.config
        report = KReport()
        drift = None if seg.fit is None or change else self._drift_k(seg, k, anchor, rate)
        prev = self.report.k if self.report is not None else None
        first = k  # the oldest trial whose data the new report uses
        if drift is not None:
            report, first = drift, anchor.trial
            if prev is not None and abs(report.k - prev) <= c.resolution:
                report = replace(report, k=prev)  # the number shown stays steady
        elif seg.fit is not None:
            report, cut, first = self._k_from_agreeing_trials(seg, q, change)
            if not cut:
                # the number shown is the steady model's k, within the fit's resolution of
                # the fit's own: that difference is part of its error
                held = abs(float(estimate.k) - float(seg.fit.params[2]))
                report = replace(report, k=float(estimate.k), se=float(np.hypot(report.se, held)))
            elif prev is not None and abs(report.k - prev) <= c.resolution:
                report = replace(report, k=prev)  # the number shown stays steady
        checked = self.checked
        if change:
            checked = None
        elif checked is not None and (
            report.measured_trial is None or report.measured_trial < checked.check_trial
        ):
            report = checked  # the newest measurement of k is the last check trial's
            first = checked.check_trial
        elif checked is not None and report.k is not None and report.se is not None:
            disputed = contested(report, checked, c.stale_z)
            if disputed is not report:  # the check stands (flagged): its data
                report, first = disputed, checked.check_trial
        report, confident = self._confident_k(report, k, first, change)
        return report, checked, confident

    def _confident_k(
        self, report: KReport, k: int, first: int, change: bool
    ) -> tuple[KReport, tuple[KReport, int, bool] | None]:
        """Step 10: (the k shown after trial k, the last confident k). A report confident at
        its measurement is the new confident k (its data end at trial k); an uncertain one
        whose data (from trial `first` on) are not the confident k's and that agrees with it is
        combined with it (`consistent_k`, with `k_jump` where the change test fired since the
        confident k). The k shown is then aged (`aged`)."""
        c, confident = self.config, self._confident
        if confident is not None and change:
            confident = (confident[0], confident[1], True)
        if not measured(report).uncertain:
            confident = (measured(report), k, False)
        elif confident is not None and confident[1] < first:
            jump = c.k_jump if confident[2] else 0.0
            combined = consistent_k(confident[0], report, k, c.k_walk, jump)
            report = report if combined is None else combined
        return aged(report, k, c.k_walk), confident

    def _k_from_agreeing_trials(
        self, seg: Segment, q: int, change: bool
    ) -> tuple[KReport, bool, int]:
        """Step 10: where the memory's oldest trials are stale for k (a drift), k is refitted
        without them (at most `stale_passes` times); (the report, whether trials were cut, the
        oldest trial it uses)."""
        c = self.config
        cut = disputed = False
        for _ in range(0 if change else c.stale_passes):
            if len(seg.memory) < 3:
                break
            drop, x0, se_rest = stale_start(
                seg.fit.params, seg.window, self.kernel, self.Ts, c.noise_floor,
                self.k_bounds, c.stale_z, c.stale_k, c.k_se_max,
                c.hac_lag if c.drift_guard else 0,
            )  # fmt: skip
            if not drop:
                break
            rest = self._segment(seg.memory[drop:], q, extra=x0)
            if abs(rest.fit.params[2] - x0[2]) > max(c.stale_z * se_rest, c.stale_k):
                # the refit does not land where the linearisation said: the fit is not in the
                # region where its own error estimate means anything; the k is in dispute
                disputed = True
                break
            seg, cut = rest, True
        report = k_report(
            seg.fit.params, seg.window, [m.k for m in seg.memory], self.kernel, self.Ts,
            c.noise_floor, self.k_bounds, c.k_se_max, c.resolution, disputed, c.hac_lag,
        )  # fmt: skip
        return report, cut, seg.memory[0].k

    def _check_step(
        self, k: int, u: np.ndarray, y: np.ndarray, previous: Selection, now: bool
    ) -> ClinicalStep:
        """Step 0: trial k was a check trial. It teaches k and nothing else (checks.check_k);
        memory, residuals, selection, model and g stay. The k shown is the check's until a
        newer trial measures k (step 10)."""
        c = self.config
        x = self.vec(self.estimate)
        x[2] = check_k(x, self.k_bounds, u, y, self.kernel, self.Ts, self.delay)
        last = self.memory[-1]
        se_c = pair_se(
            x, (last.u, last.y), (u, y), self.level, self.kernel, self.Ts, c.noise_floor,
            c.sigma_unknown, self.delay,
        )  # fmt: skip
        kk = float(x[2])
        lo, hi = self.k_bounds
        report = KReport(
            k=kk,
            se=se_c,
            at_bound=bool(min(kk - lo, hi - kk) <= c.resolution * (hi - lo)),
            measured_trial=k if se_c <= c.k_se_max else None,
            check_trial=k,
            se_max=c.k_se_max,
        )
        shown = None if self.report is None else aged(self.report, k, c.k_walk)
        report, checked = weigh(shown, report, self.checked, k, c.stale_z)
        confident = self._confident
        if not measured(report).uncertain:
            confident = (measured(report), k, False)
        report = aged(report, k, c.k_walk)
        return ClinicalStep(
            segment_residuals(self.memory),
            Selection(
                k, previous.q_f, previous.q, switched=False, last_switch=previous.last_switch
            ),
            self.estimate,
            False,
            self.memory,
            self.level,
            report,
            checked,
            self.gain,
            delay=self.delay,
            stimulated=self._stimulated + int(now),
            scan_next=self._scan_next,
            delay_fits=self._delay_fits,
            delay_fits_on=self._delay_fits_on,
            second_opinion=self._second,
            anchor=self._anchor,
            drift_rate=self._drift_rate,
            confident=confident,
        )

    def predicted_check_se(
        self, step: ClinicalStep, u_last: np.ndarray, y_last: np.ndarray, nominal: np.ndarray
    ) -> float:
        """The standard error of k a check trial after `step` would give at the probe's
        reduction, predicted from the refined model at the k shown."""
        if step.estimate is None:
            return float("inf")
        c = self.config
        x = self.vec(step.estimate, step.gain)
        if step.report.k is not None:
            x[2] = step.report.k
        return predicted_check_se(
            x, (u_last, y_last), nominal, c.check_probe, step.level, self.kernel, self.Ts,
            c.noise_floor, c.sigma_unknown, step.delay,
        )  # fmt: skip

    def commit(self, step: ClinicalStep) -> None:
        self.memory = step.memory
        self.estimate = step.estimate
        self.level = step.level
        self.report = step.report
        self.checked = step.checked
        self.gain = step.gain
        self.delay = self._delay = step.delay
        self._stimulated = step.stimulated
        self._scan_next = step.scan_next
        self._delay_fits = dict(step.delay_fits)
        self._delay_fits_on = dict(step.delay_fits_on)
        self._second = step.second_opinion
        self._anchor = step.anchor
        self._drift_rate = step.drift_rate
        self._confident = step.confident
