"""Check trials (clinical mode, not in the paper): when the patient's k shown to the therapist
has not been measured for a while, one trial runs with a fraction of the learned input.

Why: the plant is `y = F (u + k (B r~ - y))` (emmilc.md section 2 rearranged), so the patient's
own effort k only acts on the tracking error. Once the learning has converged (y = B r~) the
output is the same for every k: a fading effort (k drifting down while the arm's mechanics stay)
is invisible, and the k shown would stay at its last measurement for the rest of the session.
A check trial leaves a small error on purpose, which is what k acts on; k alone is fitted to it
(`check_k`, step 0 of fesapp.control.clinical). The learning ignores it: the next trial
continues from the last ordinary trial's input and error.

How much: the least reduction of the assistance that measures k to `target_se` on this check,
predicted from the fitted model at the k shown and the segment's noise level (the standard
error of k falls as 1 / reduction), between `least` (a noise-free arm needs almost nothing) and
1 - `lowest` (the most the therapist allows; default 30 %). With 0.03 rad of sensor noise that
is some 10 %, a lag of about 7 degrees on a 2 rad reach; without noise 1.5-3 %.

When: only where the k shown is stale (no trial of the last `after` trials determines it,
`KReport.measured_trial`) or flagged uncertain, and no detected change of the patient was less
than `after` trials ago (after a change the learning transient itself measures k). The k
shown's error holds the trials since its measurement (k walks by `k_walk` per trial,
`k_shown.aged`), so a k unmeasured for about `after` trials is flagged uncertain as well: the
two reasons are one. The wait after a check doubles each time a check confirms the k shown,
up to `wait_max` (10, 15, 15 trials: a patient whose effort holds is checked less, but a k
can never go unmeasured for longer, since a change of k alone is seen only by a check), and
falls back to `after` when a check moves it. Between checks the k shown may then be flagged
uncertain by its age alone; that is what it is. The cap is the compromise between the two
costs (ClinicalConfig.check_wait_max): each check is one trial of deliberate tracking error,
each trial without one may show a k that has changed.

The check is weighed against the k shown with that k's aged error (`weigh`): a k measured 20
trials ago counts less against a new check than one measured on the last trial.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from fesapp.control.clinical.estimate import KReport
from fesapp.control.refine import FitBounds, TrialWindow, fit, k_standard_errors, predict


@dataclass(frozen=True)
class CheckPolicy:
    """When a check trial runs and how much assistance it takes away (ClinicalConfig's check
    settings)."""

    after: int  # trials without a measurement of k before a check trial is due
    lowest: float  # the lowest fraction of the learned input a check trial may apply
    target_se: float = 0.04  # standard error of k one check should reach (tolerance 0.1 ~ 2.5 se)
    least: float = 0.015  # the smallest reduction of the assistance a check applies
    confirm_k: float = 0.05  # a check confirms the k shown if it moves it by no more than this
    probe: float = 0.1  # the reduction the prediction is computed at (any small one: se ~ 1/r)
    wait_max: int | None = None  # the longest wait after a confirming check (None: no cap)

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
        check reducing the assistance by `probe` would give."""
        if not se_at_probe < float("inf"):
            return self.lowest
        reduction = self.probe * se_at_probe / self.target_se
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
        if abs(k_after - k_before) > tolerance:
            return self.after
        return 2 * wait if self.wait_max is None else min(2 * wait, max(self.wait_max, self.after))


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
    report: KReport,
    change: bool,
    k: int,
    was_check: bool,
    predicted_se: Callable[[], float],
) -> tuple[float, Schedule]:
    """After trial k: the share of the learned input trial k+1 applies (1.0: an ordinary
    trial; below 1: a check trial) and the schedule after it (the caller commits it).
    `report` is the k shown after trial k, `change` whether the change test fired on it;
    `predicted_se()` the standard error of k a check at `policy.probe` would give (asked only
    when a check is due)."""
    last_change = k if change else schedule.last_change
    wait = schedule.wait
    if was_check:
        wait = policy.next_wait(wait, schedule.k_before, report.k, report.se)
    if change and not was_check:
        wait = policy.after
    due = policy.due(
        k, report.measured_trial, last_change, schedule.last_check, wait, bool(report.uncertain)
    )
    if not due:
        return 1.0, replace(schedule, last_change=last_change, wait=wait)
    assistance = policy.assistance(predicted_se())
    return assistance, Schedule(last_change, k + 1, wait, report.k)


def pair_se(
    x: np.ndarray,
    last: tuple[np.ndarray, np.ndarray],
    check: tuple[np.ndarray, np.ndarray],
    level: float,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    sigma_unknown: float,
    delay: int = 0,
) -> float:
    """The standard error of k from a check trial and the ordinary trial before it (which pins
    the dynamics), with all four parameters free, at the noise level `level` [rad^2]
    (`sigma_unknown` [rad] where the segment has none yet)."""
    sigma = float(np.sqrt(level)) if np.isfinite(level) else sigma_unknown
    window = TrialWindow([last[0], check[0]], [last[1], check[1]], delay)
    se = k_standard_errors(x, window, kernel, Ts, noise_floor, sigma=sigma)
    return float(se[0])


def predicted_check_se(
    x: np.ndarray,
    last: tuple[np.ndarray, np.ndarray],
    nominal: np.ndarray,
    probe: float,
    level: float,
    kernel: np.ndarray,
    Ts: float,
    noise_floor: float,
    sigma_unknown: float,
    delay: int = 0,
) -> float:
    """The standard error of k that a check reducing the nominal input by `probe` would give,
    predicted from the model x (at the k shown: k's sensitivity falls as k grows)."""
    u_check = (1.0 - probe) * np.asarray(nominal, dtype=float)
    window = TrialWindow([u_check], [u_check], delay)
    planned = predict(x, window, kernel, Ts)[0]
    return pair_se(
        x, last, (u_check, planned), level, kernel, Ts, noise_floor, sigma_unknown, delay
    )


def check_k(
    x: np.ndarray,
    k_bounds: tuple[float, float],
    u: np.ndarray,
    y: np.ndarray,
    kernel: np.ndarray,
    Ts: float,
    delay: int = 0,
) -> float:
    """What a check trial teaches: k and nothing else. k alone is fitted to the trial with the
    segment's dynamics, T and g (the rest of x) held. The trial stays out of the memory and the
    bank's residuals (there its k would contradict the segment's first trials, the old k, and
    the joint fit would trade that against T and the dynamics, which the tracking needs
    right)."""
    pinned = FitBounds(x.copy(), x.copy())
    pinned.lo[2], pinned.hi[2] = k_bounds
    return fit([x], TrialWindow([u], [y], delay), kernel, Ts, pinned).params[2]


def weigh(
    shown: KReport | None, check: KReport, checked: KReport | None, k: int, stale_z: float
) -> tuple[KReport, KReport | None]:
    """(the k shown after the check, the check result kept). A check that agrees with the k
    shown (within 2 of their joint standard error) confirms it: the two are combined with
    inverse-variance weights and k counts as measured now. One that contradicts it by more than
    `stale_z` of its own errors replaces it (the k shown was stale; flagged uncertain if the
    check's error is large). In between, the two are combined and half their difference is
    added to the error (a Birge-type allowance): a check's own error is white-noise only, and
    on a rig a model mismatch moves it by 2-3 of them (the mock rig: 0.58 +- 0.04 for a k of
    0.50 +- 0.002; in simulation with noise 0.41 +- 0.04 for 0.50), so neither measurement is
    dropped and the error shown spans both. An imprecise check (its error above k_se_max) that
    neither confirms nor contradicts leaves the k shown as it was."""
    se_c = check.se
    known = shown is not None and shown.k is not None and shown.se is not None
    # a k shown with a meaningful error (not a bound, not disputed), however old: its error
    # holds the walk since its measurement (k_shown.aged), so the weights hold its age
    comparable = (
        known and np.isfinite(se_c) and np.isfinite(shown.se)
        and not (shown.at_bound or shown.disputed)
    )  # fmt: skip
    gap = abs(check.k - shown.k) if comparable else float("inf")
    joint = float(np.hypot(se_c, shown.se)) if comparable else float("inf")
    mismatch = comparable and check.measured_trial is not None and gap <= stale_z * se_c
    if comparable and (gap <= 2.0 * joint or mismatch):
        w_s, w_c = 1.0 / max(shown.se, 1e-9) ** 2, 1.0 / se_c**2
        se = float(1.0 / np.sqrt(w_s + w_c))
        if gap > 2.0 * joint:
            se = float(np.hypot(se, gap / 2.0))
        combined = replace(
            check,
            k=float((w_s * shown.k + w_c * check.k) / (w_s + w_c)),
            se=se,
            measured_trial=k if se <= check.se_max else None,
        )
        return combined, combined
    if check.measured_trial is not None or (
        np.isfinite(se_c) and (not known or abs(check.k - shown.k) > stale_z * se_c)
    ):
        return check, check
    return (shown if shown is not None else check), checked


def contested(report: KReport, checked: KReport, stale_z: float) -> KReport:
    """Step 10: the k of the trials since the last check trial against that check's, no change
    of the patient detected in between. Where they disagree by more than `stale_z` joint
    standard errors, the check stands, flagged disputed (uncertain: the next check is due): a
    check is the one trial designed to measure k, while trials since it with a converged input
    determine k only through the model (every k explains y = B r~), and a cut of the memory can
    leave just those. On the 3-joint mock rig a drift cut left trials 14-18 of the elbow, which
    gave 0.57 +- 0.03 against the check's 0.25 +- 0.01 (the patient's 0.3, unchanged). A k the
    check does not contradict is the newer measurement and stays."""
    gap = abs(float(report.k) - float(checked.k))
    joint = float(np.hypot(report.se, checked.se))
    if not gap > stale_z * joint:
        return report
    return replace(checked, disputed=True)
