"""Check trials (clinical mode, not in the paper): when the patient's k shown to the therapist
has not been measured for a while, one trial runs with a fraction of the learned input.

Why: the plant is `y = F (u + k (B r~ - y))` (emmilc.md section 2 rearranged), so the patient's
own effort k only acts on the tracking error. Once the learning has converged (y = B r~) the
output is the same for every k: a fading effort (k drifting down while the arm's mechanics stay)
is invisible, and the k shown would stay at its last measurement for the rest of the session.
A check trial leaves a small error on purpose, which is what k acts on; k alone is fitted to it
(fesapp.control.clinical). The learning ignores it: the next trial continues from the last
ordinary trial's input and error.

How much: the least reduction of the assistance that measures k to `target_se` on this check,
predicted from the fitted model at the k shown and the segment's noise level (the standard
error of k falls as 1 / reduction), between `least` (a noise-free arm needs almost nothing) and
1 - `lowest` (the most the therapist allows; default 30 %). With 0.03 rad of sensor noise that
is some 10 %, a lag of about 7 degrees on a 2 rad reach; without noise 1.5-3 %.

When: only where the k shown is stale (no trial of the last `after` trials determines it,
`KReport.measured_trial`) or flagged uncertain, and no detected change of the patient was less
than `after` trials ago (after a change the learning transient itself measures k). The wait
after a check doubles each time a check confirms the k shown (10, 20, 40 trials: a patient
whose effort holds is checked less and less) and falls back to `after` when a check moves it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from fesapp.control.clinical import (
    K_SE_MAX,
    STALE_Z,
    ClinicalStep,
    KReport,
)
from fesapp.control.refine import FitBounds, TrialWindow, fit, k_standard_errors, predict
from fesapp.control.switching import Selection

if TYPE_CHECKING:
    from fesapp.control.clinical import ClinicalState

PROBE = 0.1  # the reduction the prediction is computed at (any small one: se is ~ 1/reduction)


@dataclass(frozen=True)
class CheckPolicy:
    after: int  # trials without a measurement of k before a check trial is due
    lowest: float  # the lowest fraction of the learned input a check trial may apply
    target_se: float = 0.04  # standard error of k one check should reach (tolerance 0.1 ~ 2.5 se)
    least: float = 0.015  # the smallest reduction of the assistance a check applies
    confirm_k: float = 0.05  # a check confirms the k shown if it moves it by no more than this

    def __post_init__(self) -> None:
        if int(self.after) != self.after or self.after < 2:
            raise ValueError(
                f"check_after must be a whole number of trials >= 2, got {self.after!r}"
            )
        if not 0.0 <= self.lowest < 1.0 - self.least:
            raise ValueError(
                f"check_assistance (the lowest assistance of a check trial) must be a fraction "
                f"in [0, {1.0 - self.least:g}), got {self.lowest!r}"
            )

    def assistance(self, se_at_probe: float) -> float:
        """The fraction of the learned input to apply, from the standard error of k that a
        check reducing the assistance by PROBE would give."""
        if not se_at_probe < float("inf"):
            return self.lowest
        reduction = PROBE * se_at_probe / self.target_se
        return float(1.0 - min(max(reduction, self.least), 1.0 - self.lowest))

    def due(
        self,
        k: int,
        measured: int | None,
        last_change: int,
        last_check: int | None,
        wait: int,
        uncertain: bool = False,
    ) -> bool:
        """Whether trial k + 1 should be a check trial, decided after trial k; `wait` is the
        current wait after a check (`next_wait`); `uncertain`: the k shown is flagged (e.g. on
        the fit's bound), which a check may settle."""
        if k - last_change < self.after:
            return False
        if last_check is not None and k - last_check < wait:
            return False
        return uncertain or measured is None or k - measured >= self.after

    def next_wait(
        self, wait: int, k_before: float | None, k_after: float | None, se: float | None = None
    ) -> int:
        """The wait after a check that moved the k shown from k_before to k_after; it confirms
        k when the move is within confirm_k or within 2 of the check's standard errors."""
        if k_before is None or k_after is None:
            return self.after
        tolerance = max(self.confirm_k, 2.0 * se) if se is not None and se < 1 else self.confirm_k
        return 2 * wait if abs(k_after - k_before) <= tolerance else self.after


@dataclass(frozen=True)
class Schedule:
    """Where the check trials stand after a trial: the trial of the last detected change, of
    the last check, the current wait after a check, and the k shown before that check."""

    last_change: int = 1
    last_check: int | None = None
    wait: int = 0
    k_before: float | None = None


def plan(
    policy: CheckPolicy,
    schedule: Schedule,
    state: ClinicalState,
    step: ClinicalStep,
    k: int,
    was_check: bool,
    u_last: np.ndarray,
    y_last: np.ndarray,
    nominal: np.ndarray,
) -> tuple[float, Schedule]:
    """After trial k: the share of the learned input trial k+1 applies (1.0: an ordinary
    trial; below 1: a check trial) and the schedule after it (the caller commits it)."""
    report = step.report
    last_change = k if step.change else schedule.last_change
    wait = schedule.wait
    if was_check:
        wait = policy.next_wait(wait, schedule.k_before, report.k, report.se)
    if step.change and not was_check:
        wait = policy.after
    due = policy.due(
        k, report.measured_trial, last_change, schedule.last_check, wait, bool(report.uncertain)
    )
    if not due:
        return 1.0, replace(schedule, last_change=last_change, wait=wait)
    assistance = policy.assistance(predicted_se(state, step, u_last, y_last, nominal))
    return assistance, Schedule(last_change, k + 1, wait, report.k)


# The noise level a check trial is sized for when the segment has none yet (about 1 degree).
SIGMA_UNKNOWN = 0.02


def _pair_se(state: ClinicalState, x: np.ndarray, last: tuple, check: tuple, level: float) -> float:
    """The standard error of k from a check trial and the ordinary trial before it (which pins
    the dynamics), with all four parameters free, at the noise level `level` [rad^2]."""
    c = state.engine.config
    sigma = float(np.sqrt(level)) if np.isfinite(level) else SIGMA_UNKNOWN
    window = TrialWindow([last[0], check[0]], [last[1], check[1]])
    se = k_standard_errors(x, window, state.engine.kernel, c.Ts, c.noise_floor, sigma=sigma)
    return float(se[0])


def predicted_se(
    state: ClinicalState, step: ClinicalStep, u_last: np.ndarray, y_last: np.ndarray, nominal
) -> float:
    """The standard error of k that a check reducing the nominal input by PROBE would give,
    predicted from the fitted model at the k shown (k's sensitivity falls as k grows)."""
    if step.estimate is None:
        return float("inf")
    x = state.vec(step.estimate)
    if len(x) > 4:
        x[4] = step.gain
    if step.report.k is not None:
        x[2] = step.report.k
    u_check = (1.0 - PROBE) * np.asarray(nominal, dtype=float)
    window = TrialWindow([u_check], [u_check])
    planned = predict(x, window, state.engine.kernel, state.engine.config.Ts)[0]
    return _pair_se(state, x, (u_last, y_last), (u_check, planned), step.level)


def measure(state: ClinicalState, k: int, u: np.ndarray, y: np.ndarray) -> ClinicalStep:
    """What a check trial teaches: k and nothing else. k alone is fitted to it with the
    segment's dynamics, T and g; the trial stays out of the memory and the bank's residuals (there
    its k would contradict the segment's first trials, the old k, and the joint fit would trade
    that against T and the dynamics, which the tracking needs right). The k shown is the
    check's until a newer trial measures k (ClinicalState.step)."""
    est = state.estimate
    x = state.vec(est)
    lo, hi = state.bounds.lo[2], state.bounds.hi[2]
    pinned = FitBounds(x.copy(), x.copy())
    pinned.lo[2], pinned.hi[2] = lo, hi
    kernel, Ts = state.engine.kernel, state.engine.config.Ts
    x[2] = fit([x], TrialWindow([u], [y]), kernel, Ts, pinned).params[2]
    last = state.memory[-1]
    se_c = _pair_se(state, x, (last[0], last[1]), (u, y), state.level)
    kk = float(x[2])
    report = KReport(
        k=kk,
        se=se_c,
        at_bound=bool(min(kk - lo, hi - kk) <= 0.005 * (hi - lo)),
        measured_trial=k if se_c <= K_SE_MAX else None,
        check_trial=k,
    )
    report, checked = _weigh(state.report, report, state.checked, k)
    prev = state.engine.selection
    return ClinicalStep(
        np.sum([m[2] for m in state.memory], axis=0),
        Selection(k, prev.q_f, prev.q, switched=False, last_switch=prev.last_switch),
        est,
        False,
        state.memory,
        state.level,
        report,
        checked,
        state.gain,
    )


def _weigh(shown: KReport | None, check: KReport, checked: KReport | None, k: int):
    """(the k shown after the check, the check result kept). A check that agrees with the k
    shown (within 2 of their joint standard error) confirms it: the two are combined with
    inverse-variance weights and k counts as measured now. One that contradicts it by more than
    STALE_Z of its own errors replaces it (the k shown was stale; flagged uncertain if the
    check's error is large), as does a check that measured k to K_SE_MAX. An imprecise check
    that neither confirms nor contradicts leaves the k shown as it was."""
    se_c = check.se
    known = shown is not None and shown.k is not None and shown.se is not None
    agrees = (
        known
        and np.isfinite(se_c)
        and not shown.uncertain
        and abs(check.k - shown.k) <= 2.0 * float(np.hypot(se_c, shown.se))
    )
    if agrees:
        w_s, w_c = 1.0 / max(shown.se, 1e-9) ** 2, 1.0 / se_c**2
        combined = replace(
            check,
            k=float((w_s * shown.k + w_c * check.k) / (w_s + w_c)),
            se=float(1.0 / np.sqrt(w_s + w_c)),
            measured_trial=k,
        )
        return combined, combined
    if check.measured_trial is not None or (
        np.isfinite(se_c) and (not known or abs(check.k - shown.k) > STALE_Z * se_c)
    ):
        return check, check
    return (shown if shown is not None else check), checked
