"""The clinical mode's estimator (not in the paper). The paper's estimator is a bank of
candidates scored by their Kalman residuals `inc_i[b]` with infinite memory (emmilc.md
section 4); the clinical mode keeps the bank but gives it memory that is long while nothing
changes and cut when a change is detected, hysteresis on its selection, and a continuous
least-squares fit of the patient's parameters theta = (zeta, omega, k, T) (and with `fit_gain`
the stimulation's effectiveness g) around the selected candidate. Every setting and constant
is in `ClinicalConfig` (config.py), with its why.

After trial k, given its applied input u_k, measured output y_k and the bank's increments
inc_i[k] (`ClinicalState.step`, state.py; each step a function of the file named):

0. Check trial (checks.py, `check_k`). If trial k was a check trial (a fraction of the learned
   input, applied so that k acts on a small error): fit k alone to it, all else of theta held;
   weigh it against the k shown (`weigh`). Memory, residuals, selection and theta stay; stop.
1. Memory (memory.py, `bounded_memory`). Append trial k to the segment (the trials since the
   last detected change); keep its first `anchor` trials and its last `window`.
2. Residuals (memory.py, `segment_residuals`). `r_i = sum of inc_i[b] over the memory`.
3. Joint fit (fit.py; `fesapp.control.refine.fit`). Least squares of the output error of the
   memory over theta, started from theta_{k-1} and the selected candidate q(k-1) (a fresh fit:
   `start_candidates`, the bank's best distinct dynamics; while q, the segment and the delay
   stay, the second start is where it ended after trial k-1, `_second_start`); with g, a prior
   `g ~ N(g_{k-1}, gain_step_sd^2)` (`gain_prior`). The model's FES input is delayed by d
   whole samples (`TrialWindow(..., delay)`); d is chosen by the fit's residual over other
   delays (state.py, `_delay_fit`): all of 0..delay_max on the first stimulated trials and
   after a change, else d - 1 and d + 1 (each started from the better of the fit at d and the
   last trial's fit at that delay, `_delay_start`); a change of d must gain `delay_margin`
   noise variances.
4. Change test (change.py, `trial_errors`, `unexplained_trials`). Each trial's mean squared
   error e_b under the fit; trial k unexplained, `e_k > change_ratio * max(level, noise_floor^2)`
   with `level` the segment's noise level: the patient changed, go to 7.
5. Cuts (change.py). Older trials unexplained (a change detected late): the memory restarts
   after the last of them and is refitted (3). A drift: where refitting the newer trials alone
   would lower their error by more than `drift_score` noise variances (`drift_split`), the
   memory restarts there and is refitted (3).
6. Noise level. `level = min(level, mean of e_b over the memory)`.
7. Restart (on a change only). The memory is trial k alone, `r_i = inc_i[k]`, `level = inf`,
   and theta is fitted afresh from the bank's best candidates (3).
8. Selection (selection.py, `select_with_hysteresis`). `q_f = argmin_i r_i` replaces q(k-1)
   only if `r_qf < (1 - hysteresis) r_q` and the dwell has passed; on a change at once.
9. Refined model (fit.py, `refined_model`). theta_k from the fit, or theta_{k-1} where the fit
   did not move beyond its `resolution` (the controller stays steady).
10. The k shown (k_shown.py, `stale_start`, `k_report`). Where the memory's oldest trials are
    stale for k (dropping them moves k by more than `stale_z` standard errors), k is refitted
    without them; its standard error from the fit's Fisher information or, where larger, the
    residual-based (Newey-West) one, plus the held k's offset from the fit's; flagged
    uncertain above `k_se_max` or on the fit's bound; the last check trial's k where it is
    newer. In a drift (the change test firing on short segments: two anchors, the one-trial
    segments after a change or a cut, at most `drift_gap` trials apart) and for `drift_gap`
    trials after the newest anchor, the k shown is instead a Kalman step (drift.py,
    `drift_prior`, `posterior_k_se`): the newest trial fitted with the anchor's fit as a prior
    widened by the drift per trial since, its standard error the posterior's. A new k that is
    uncertain by its standard error and agrees (within 2 of them) with the last confident k,
    from other trials, does not replace it: the k shown is their precision-weighted mean, a
    Kalman measurement update, with the posterior's error, the confident k's widened by
    `k_jump` where a change was detected since (k_shown.py, `consistent_k`). Last, the age of
    the measurement: k walks by `k_walk` per trial, so the error shown is
    `sqrt(se^2 + n k_walk^2)`, n the trials since `measured_trial` (k_shown.py, `aged`), and a
    k unmeasured for about 10 trials is uncertain (which makes a check due, checks.py).

The engine then builds the controller of trial k+1 (fesapp.control.engine): NOILC on theta_k
with its input delayed by d (`noilc.delayed_plant`; its reference `B r~` uses the refined T,
its voluntary effort the refined k, entering d samples early), carrying the
input over (bumpless); and, with check trials on, decides whether trial k+1 is a check trial
and at what assistance (checks.py, `plan`, `CheckPolicy`).
"""

from fesapp.control.clinical.config import ClinicalConfig
from fesapp.control.clinical.estimate import ClinicalEstimate, ClinicalStep, KReport, Trial
from fesapp.control.clinical.state import ClinicalState

__all__ = [
    "ClinicalConfig",
    "ClinicalEstimate",
    "ClinicalState",
    "ClinicalStep",
    "KReport",
    "Trial",
]
