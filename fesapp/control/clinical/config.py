"""`ClinicalConfig`: every setting and every constant of the clinical estimator, with its why.

The defaults are the clinical mode's (docs/control.md). The paper's eight parameters are
`fesapp.control.config.PaperConfig`; a clinical engine has both (`EngineConfig(paper,
clinical)`), a paper engine only the first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesapp.control.clinical.checks import CheckPolicy


@dataclass(frozen=True)
class ClinicalConfig:
    """The clinical estimator (fesapp.control.clinical, steps 1-10)."""

    # -- the options a session or a scenario sets ------------------------------------------
    # Step 8: a challenger must beat the selected residual by this fraction, so that a patient
    # between grid points does not make the selection chatter.
    hysteresis: float = 0.2
    # Step 1: memory, the last `window` trials since the last change (+ the first `anchor`);
    # None: the whole segment.
    window: int | None = 20
    # Step 4: the change test fires when the newest trial's mean squared error exceeds this
    # many times the segment's noise level; None: no change test.
    change_ratio: float | None = 2.0
    # Step 3: fit (zeta, omega, k, T) continuously; False: the bank's candidate only.
    refine: bool = True
    # Check trials (fesapp.control.clinical.checks): with the k shown unmeasured for
    # `check_after` trials, one trial applies at least `check_assistance` of the learned input.
    check_after: int | None = 10
    check_assistance: float = 0.7
    # Step 5: cut the memory where refitting its newer trials alone would lower their error by
    # more than this many noise variances (a score test); None: no drift test.
    drift_score: float | None = 25.0
    # Step 3: fit the stimulation's effectiveness g with the patient: how much muscle input one
    # unit of the calibrated stimulation map delivers (ramp error, fatigue).
    fit_gain: bool = True
    # The output error [rad] treated as noise: no change test fires and no standard error
    # shrinks below it. 0.005 rad (0.3 degrees) suits the simulated arm; a rig's own mismatch
    # with the model (pulses at the stimulation frequency, encoder steps, a real arm's
    # nonlinearity) is larger, and a session sets its own.
    noise_floor: float = 0.005
    # Robust ILC (fesapp.control.qfilter): the next input is low-passed at this frequency [Hz]
    # so that what the model gets wrong in phase (pulsed stimulation, delays) is not learned.
    q_filter_hz: float | None = None
    # Step 5 on a rig: a drift cut must leave trials that determine k by themselves (a rig's
    # mismatch repeats from trial to trial; it is not white noise, see `drift_split`).
    drift_guard: bool = False
    # Step 3: the input delay between the stimulation and the muscle (electromechanical
    # delay, a pulse train's hold): the model is `y = G (k B_T r~ + g u(t - d))`, d a whole
    # number of samples in [0, delay_max_s / Ts] chosen by the fit's residual (`fit_delay`),
    # and the NOILC design learns through the same delay. `delay_prior_s`: a measured delay
    # (the calibration ramp's) the fit starts from; with `fit_delay` False it is used as is.
    fit_delay: bool = True
    delay_prior_s: float | None = None
    delay_max_s: float = 0.08

    # -- the estimator's constants (not options a session sets; here so they are stated) --
    # Step 1: trials kept from the start of each segment. Right after a change the input is far
    # from converged, and those trials are what separates k from the dynamics (with a converged
    # input every model explains the data about equally).
    anchor: int = 5
    # Step 3: bank candidates (best distinct dynamics) a fresh fit starts from.
    starts: int = 3
    # Step 10: the k shown is uncertain when its standard error exceeds this (about +-0.1 at
    # 95 %, the suite's tolerance) or when the fit ran to its bound.
    k_se_max: float = 0.05
    # Step 10: the memory's oldest trials are stale for k when dropping them moves k by more
    # than `stale_z` standard errors and by more than `stale_k`; at most `stale_passes` cuts.
    stale_z: float = 3.0
    stale_k: float = 0.02
    stale_passes: int = 2
    # Step 5: at least this many trials stay after a drift cut.
    drift_keep: int = 3
    # Step 3: the range of g the fit allows: the ramp calibrates the map to g = 1, and neither
    # its error nor a session's fatigue is a factor of 3.
    gain_bounds: tuple[float, float] = (0.3, 3.0)
    # Step 3: the prior on g, centred on the last estimate with this spread: g walks by about
    # this much per trial unless the data say more. Without it g also absorbs a little of
    # everything else the fit gets wrong (0.5 % of g for a few samples of T).
    gain_step_sd: float = 0.02
    # Step 9: the fit's resolution: 0.5 % in zeta, omega and g, 0.005 in k (also the k shown's
    # steadiness, and "on the bound" is within 0.5 % of k's range of it).
    resolution: float = 0.005
    # Check trials: the reduction the standard error of a check is predicted at (any small
    # one: the standard error is ~ 1 / reduction), and the noise level a check is sized for
    # when the segment has none yet (about 1 degree).
    check_probe: float = 0.1
    sigma_unknown: float = 0.02
    # Check trials: the standard error of k one check should reach (tolerance 0.1 ~ 2.5 se),
    # the smallest reduction a check applies, and how far a check may move the k shown and
    # still confirm it.
    check_target_se: float = 0.04
    check_least: float = 0.015
    check_confirm_k: float = 0.05
    # Check trials: the longest wait after a check that confirmed the k shown (the wait doubles
    # from `check_after` while checks confirm k); None: no cap. A change of k alone is seen
    # only by a check, so this bounds how long the k shown can be wrong; each check costs
    # tracking error (a constant patient gains nothing from it). 15 (the wait 10, 15, 15):
    # on the suite, trials 16-40, gain_step_k's k near 0.40 (doubling, check at 35) -> 0.60
    # (check at 30), every constant case's error ratio within 0.01 of the doubling's; no
    # doubling (10, 10, ...) reaches 0.80 but costs the constant cases 10-25 % more error
    # (between_grid_a 1.46 -> 1.62, noise_003_between 1.57 -> 1.99, delay_20_const 0.97 ->
    # 1.09). In 15 trials the walk (`k_walk`) moves k by 0.06 (one sd).
    check_wait_max: int | None = 15
    # Step 3: another delay replaces the current one only where it lowers the memory's squared
    # error by more than this many noise variances (a likelihood ratio for one parameter far
    # beyond chi-squared(1)'s 1e-3 tail), so the model does not chatter between neighbours.
    delay_margin: float = 10.0
    # Step 3: every whole delay in the range is tried on the first trials with stimulation
    # and after a change, then the neighbours of the current one (d - 1, d + 1).
    delay_scan_trials: int = 3
    # Step 10 in a drift (clinical.drift): two anchors (first trials of a segment, after a
    # change or a cut to one trial) at most this many trials apart measure a drift (the change
    # test firing on consecutive short segments), and for this many trials after its anchor
    # the k shown is the anchor's fit carried over by that drift and updated by the newest
    # trial; beyond it the drift is an extrapolation. None: the k shown of the segment's fit.
    drift_gap: int | None = 5
    # Step 10, the age of a measurement (k_shown.aged): between measurements the patient's k
    # walks, `k_{b+1} = k_b + N(0, k_walk^2)` per trial, so a k measured n trials ago is shown
    # with `sqrt(se^2 + n k_walk^2)`. 0.016 per trial: over a 60-trial session (some 30 min)
    # the walk's spread is 0.12, a fifth to a quarter of a typical k of 0.4-0.6, which is what
    # fatigue and attention move a stroke patient's own effort by within a session (a stronger
    # change, e.g. k halving, is a change the learning transient or a check finds); and a k
    # measured exactly is flagged uncertain (2 se above 0.1) after 10 trials, the check
    # policy's `check_after`: "stale" and "uncertain" are then one statement.
    k_walk: float = 0.016
    # Step 10 (k_shown.consistent_k): a detected change of the patient (the change test) may
    # have moved k by more than the walk; the last confident k then counts with this much more
    # standard error (once: the walk covers the trials after it) where it is combined with an
    # uncertain new one. 0.1: the tolerance the k shown is read to, so that a vague new k
    # after a change pulls the combination away from the old k and the combination is flagged
    # uncertain, while a new k as vague as the fit of a trial that does not determine it
    # (a standard error of 0.3-0.6) still leaves the old k.
    k_jump: float = 0.1
    # Step 10: the k shown's standard error allows for residuals correlated along the trial
    # (a model that is not exact: Newey-West, Bartlett weights up to this lag [samples]).
    hac_lag: int = 40

    def __post_init__(self) -> None:
        if not (np.isfinite(self.hysteresis) and 0 <= self.hysteresis < 1):
            raise ValueError(f"hysteresis must be in [0, 1), got {self.hysteresis!r}")
        if self.window is not None and (int(self.window) != self.window or self.window < 1):
            raise ValueError(f"window must be a whole number of trials >= 1, got {self.window!r}")
        if self.change_ratio is not None and not (
            np.isfinite(self.change_ratio) and self.change_ratio > 1
        ):
            raise ValueError(f"change_ratio must be a number > 1, got {self.change_ratio!r}")
        if self.check_after is not None:
            if not self.refine:
                raise ValueError("check trials (check_after) need the continuous fit (refine)")
            self.check_policy()  # validates check_after and check_assistance
        if self.drift_score is not None:
            if not self.refine:
                raise ValueError("the drift test (drift_score) needs the continuous fit (refine)")
            if not (np.isfinite(self.drift_score) and self.drift_score > 0):
                raise ValueError(f"drift_score must be a positive number, got {self.drift_score!r}")
        if not (np.isfinite(self.noise_floor) and 0 < self.noise_floor < 0.5):
            raise ValueError(
                f"noise_floor must be a positive angle below 0.5 rad, got {self.noise_floor!r}"
            )
        if self.drift_gap is not None and (
            int(self.drift_gap) != self.drift_gap or self.drift_gap < 1
        ):
            raise ValueError(
                f"drift_gap must be a whole number of trials >= 1, got {self.drift_gap!r}"
            )
        for key in ("delay_prior_s", "delay_max_s"):
            v = getattr(self, key)
            if v is not None and not (np.isfinite(v) and 0.0 <= v <= 0.2):
                raise ValueError(f"{key} must be a delay in [0, 0.2] s, got {v!r}")
        if self.fit_gain and not self.refine:
            raise ValueError("fitting the stimulation's effectiveness (fit_gain) needs refine")

    def delay_range(self, Ts: float) -> tuple[int, int, int]:
        """(the first delay the fit uses, the smallest and the largest it may choose), in
        samples of Ts."""
        start = 0 if self.delay_prior_s is None else round(self.delay_prior_s / Ts)
        if not self.fit_delay:
            return start, start, start
        top = max(round(self.delay_max_s / Ts), start)
        return start, 0, top

    def check_policy(self) -> CheckPolicy | None:
        """The check-trial policy, or None when check trials are off."""
        if self.check_after is None:
            return None
        return CheckPolicy(
            self.check_after,
            self.check_assistance,
            self.check_target_se,
            self.check_least,
            self.check_confirm_k,
            self.check_probe,
            self.check_wait_max,
        )


SENSOR_FLOOR_RAD = 0.005  # the angle sensor's own noise level: no fit is more precise
PULSED_FLOOR_RAD = 0.02  # a pulsed rig's mismatch with the model (measured on the mock rig)
Q_FILTER_DIVISOR = 6.0  # the Q-filter's cut-off: the pulse rate divided by this


def clinical_options(
    Ts: float,
    *,
    pulse_hz: float | None = None,
    noise_rad: float | None = None,
    delay_s: float | None = None,
) -> dict[str, object]:
    """The clinical mode's settings from what is measured about the rig, for the session and
    the suite alike (one clinical mode; docs/control.md, "On a rig").

    - `pulse_hz`: the rate at which stimulation pulses reach the muscle, held in between
      (None: every sample, as in simulation). Below the sample rate the model's 100 Hz input is
      not what the muscle gets: the learning is low-passed at a sixth of the pulse rate
      (Q-filter: NOILC converges only where the model's phase is within 90 degrees, and the
      pulsed, delayed stimulation is not at high frequency), the mismatch counts as noise down
      to 0.02 rad (it repeats from trial to trial and does not average out), and a drift cut
      must leave trials that determine k (the drift guard: the score test assumes white noise).
    - `noise_rad`: the measured or expected output noise [rad]; the noise floor is never below
      it nor below the sensor's 0.005 rad.
    - `delay_s`: a measured input delay (the calibration ramp's), the delay the fit starts from.
    """
    pulsed = pulse_hz is not None and pulse_hz * Ts < 1.0 - 1e-9
    if pulse_hz is not None and not (np.isfinite(pulse_hz) and pulse_hz > 0):
        raise ValueError(f"pulse_hz must be a positive rate, got {pulse_hz!r}")
    floor = max(SENSOR_FLOOR_RAD, float(noise_rad or 0.0))
    if pulsed:
        floor = max(floor, PULSED_FLOOR_RAD)
    return {
        "noise_floor": floor,
        "q_filter_hz": pulse_hz / Q_FILTER_DIVISOR if pulsed else None,
        "drift_guard": pulsed,
        "delay_prior_s": delay_s,
    }
