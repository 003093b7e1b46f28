"""What the live screen says, as plain functions of the runner's values (no widgets here).

Angles in degrees, errors as RMS degrees, durations in seconds, the model as its movement
duration and ζ/ω (the only k is the patient's own effort); key guidance that names only keys
that work in the current state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesapp.control.engine import TrialUpdate
from fesapp.effort_wording import (
    K_LABEL,
    assistance_note,
    k_cell,
    k_sentence,
    next_check_sentence,
    percent,
)
from fesapp.session.runner import SessionRunner
from fesapp.session.safety.calibration import RampResult
from fesapp.session.state import State
from fesapp.session.trial.record import TrialSummary
from fesapp.tui.widgets.trial_table import movement_cell
from fesapp.units import rms_deg, seconds
from fesapp.wording import ABORTS, abort_sentence, degrees_text, next_step


@dataclass(frozen=True)
class Progress:
    """Where the session stands, for the key checks and the banner."""

    state: State
    voluntary_done: bool  # a complete voluntary-only trial 0 was learnt from
    ramp_done: bool  # the stimulation ramp finished (map calibrated or default kept)
    busy: bool  # a worker (calibration, re-arm, end) is running

    @property
    def calibrated(self) -> bool:
        return self.voluntary_done and self.ramp_done


def refusal(action: str, p: Progress) -> str | None:
    """Why a live-screen key does nothing now (None: it works)."""
    if p.busy and action in ("calibrate", "trial", "rearm", "end"):
        return "Wait: the calibration, re-arm or end in progress must finish first."
    s = p.state
    if s in (State.TRIAL, State.CALIBRATION) and action in ("calibrate", "trial", "rearm", "end"):
        return "Stimulation or calibration is running: Space stops it."
    if s is State.RESET_INTERVAL and action in ("calibrate", "trial", "rearm", "end"):
        return "Learning from the last trial: a moment."
    if action == "calibrate":
        if s is State.SAFE_STOP:
            return "Safe stop: press R to re-arm first."
        if p.calibrated:
            return "Already calibrated: T starts the next trial."
        return None
    if action == "trial":
        if s is State.SAFE_STOP:
            return "Safe stop: press R to re-arm first (re-arming does not stimulate)."
        if not p.voluntary_done:
            return "Not calibrated yet: press C for the voluntary trial and the ramp first."
        if not p.ramp_done:
            return "The stimulation ramp is not done: press C to run it."
        return None
    if action == "rearm":
        return None if s is State.SAFE_STOP else "Nothing to re-arm: the session is not stopped."
    if action == "end":
        return None if s in (State.SETUP, State.READY, State.SAFE_STOP) else "Not now."
    return None


def guidance(p: Progress) -> str:
    """The banner's hint: the keys that work now, in plain words."""
    s = p.state
    if s is State.TRIAL:
        return "Space: E-STOP"
    if s is State.CALIBRATION and not p.voluntary_done:
        return "voluntary trial 0: the patient moves alone, no stimulation · Space: E-STOP"
    if s is State.CALIBRATION:
        return "Space: E-STOP · stimulation ramp: the patient stays relaxed, no own movement"
    if s is State.RESET_INTERVAL:
        return "no stimulation, learning from the trial"
    if s is State.ENDED:
        return "no stimulation"
    if p.busy:
        return "please wait"
    if s is State.SAFE_STOP:
        return "stimulation stopped · R: re-arm · E: end the session"
    if not p.voluntary_done:
        return "C: calibrate (voluntary trial 0, then the stimulation ramp) · E: end"
    if not p.ramp_done:
        return "C: run the stimulation ramp (patient relaxed) · E: end"
    return "T: start the next trial · E: end the session"


def stop_text(summary: TrialSummary) -> str:
    """Why the last trial stopped and what to do, in the therapist's words."""
    kind = summary.abort_kind
    detail = f" ({degrees_text(summary.abort_detail)})" if summary.abort_detail else ""
    what = abort_sentence(kind, summary.abort_detail)  # names the joint that left its window
    return f"Trial {summary.index}: {what}{detail} {next_step(kind)}".strip()


def ramp_stop_text(reason: str) -> str:
    """Why the stimulation ramp stopped (the state machine's safe-stop reason) and what next."""
    kind = reason.partition(": ")[0]
    if kind in ABORTS:
        return f"Stimulation ramp: {abort_sentence(kind)} {next_step(kind)} C then runs it again."
    return f"Stimulation ramp stopped ({reason}): press R to re-arm, then C runs it again."


def missing_text(summary: TrialSummary) -> str:
    """The trial's message when the loop missed samples ('' if none), e.g. 'Trial 3: 12 samples
    missed (a 120 ms stall); not used for learning. The next trial repeats its stimulation.'"""
    note = summary.missing_note
    if not note:
        return ""
    if summary.missing is not None and not summary.missing.learnable and summary.result.complete:
        note += ". The next trial repeats this trial's stimulation plan"
    return f"Trial {summary.index}: {note}."


def model_text(summary: TrialSummary | None, period_s: float) -> str:
    """The model the controller uses next, without its k: the panel above it shows the
    patient's own effort k, the only k a therapist reads (in clinical mode this model is fitted
    to the patient; in paper mode its k is a bank value, not a measurement)."""
    if summary is None or summary.update is None:
        return "Selected model: none yet (after the first complete trial)"
    p = summary.update.model  # clinical mode: the fitted patient the controller uses
    switched = "  [b yellow]switched[/]" if summary.update.switched else ""
    fitted = " (fitted)" if summary.update.estimate is not None else ""
    return (
        f"Selected model after trial {summary.index}{fitted}{switched}\n"
        f"movement {seconds(p.T, period_s):.2f} s · ζ {p.zeta:.3g} · ω {p.omega:.3g} rad/s"
    )


def effort_text(summary: TrialSummary | None, clinical: bool) -> str:
    """The patient's own effort k as the therapist reads it (clinical mode; '' in paper mode,
    which does not estimate it)."""
    u = None if summary is None or summary.update is None else summary.update.clinical
    if u is None or u.k_shown is None:
        return f"{K_LABEL}: measured after the first complete trial." if clinical else ""
    text = k_sentence(u.k_shown, u.k_se, u.k_uncertain, summary.k_measured_on)
    gain = u.gain  # the stimulation's effectiveness (fesapp.effort_wording)
    return text if gain is None else f"{text}\nStimulation effect {percent(gain)}"


def next_trial_text(index: int, last: TrialUpdate | None) -> str:
    """'next: trial 4', and before a check trial what it will do, in one sentence (`last`: the
    newest learning step, which planned the coming trial)."""
    # paper mode plans no check trial; a multi-joint update plans one per joint
    u = None if last is None else getattr(last, "clinical", None)
    check = "" if u is None else next_check_sentence(u.next_check, u.next_assistance)
    return f"next: trial {index}" + (f". {check}" if check else "")


def detail_text(
    runner: SessionRunner,
    live: dict[str, np.ndarray] | None,
    N: int,
    period_s: float,
    ramp_done: bool,
    ramp_aborted: bool,
) -> str:
    """The banner's detail line: the running trial's time, why the session stopped, or what
    the next trial will be (`live`: the runner's samples so far, None between trials)."""
    state = runner.state
    if live is not None and state in (State.TRIAL, State.CALIBRATION):
        n = len(live["time"])
        if state is State.TRIAL:
            return trial_progress(f"trial {runner.next_trial_index}", n, N, period_s)
        if runner.last_update is None:
            return trial_progress("voluntary trial 0", n, N, period_s)
        pulse = int(live["pulse_us"][-1].max()) if n else 0  # the ramping channel's
        ramp = trial_progress("stimulation ramp", n, None, period_s)
        return f"{ramp}, pulse width {pulse} us (ends at the target movement)"
    if state is State.SAFE_STOP and runner.trials:
        last = runner.trials[-1]
        if last.abort_kind:
            return stop_text(last)
    if state is State.SAFE_STOP and ramp_aborted:
        stops = [why for _, to, why in runner.machine.history if to is State.SAFE_STOP]
        return ramp_stop_text(stops[-1] if stops else "stopped")
    if state is State.READY and runner.last_update is not None and ramp_done:
        return next_trial_text(runner.next_trial_index, runner.last_update)
    return ""


def ramp_text(ramp: RampResult | None, aborted: bool = False) -> str:
    if aborted:
        return "Stimulation ramp: stopped before the end; C runs it again after re-arming."
    if ramp is None:
        return "Stimulation ramp: not run yet."
    if ramp.target_us is None:
        return (
            "Stimulation ramp: the target movement was not reached within the limits; "
            "the default stimulation map is used."
        )
    return (
        f"Stimulation ramp: joint moved at {ramp.motor_threshold_us} us, target movement at "
        f"{ramp.target_us} us (map threshold {ramp.threshold_us:.0f} us, "
        f"gain {ramp.gain_us:.0f} us per unit)."
    )


def trial_progress(what: str, done_samples: int, total_samples: int | None, period_s: float) -> str:
    """'trial 3: 1.2 s of 4.0 s, 2.8 s left' (no total: the ramp ends when the target is met)."""
    elapsed = seconds(done_samples, period_s)
    if total_samples is None:
        return f"{what}: {elapsed:.1f} s"
    total = seconds(total_samples, period_s)
    return f"{what}: {elapsed:.1f} s of {total:.1f} s, {max(total - elapsed, 0.0):.1f} s left"


def _rms(norm: float | None, samples: int) -> str:
    value = rms_deg(norm, samples)
    return "" if value is None else f"{value:.1f}"  # the header names the unit


def trial_cells(s: TrialSummary, period_s: float) -> tuple[str, ...]:
    """The live trial table's row (columns: `fesapp.tui.widgets.trial_table.TRIAL_COLUMNS`)."""
    u = s.update
    note = "voluntary only" if s.voluntary else ""
    if s.abort_kind:
        note = abort_sentence(s.abort_kind)
    check = assistance_note(s.check_trial, s.assistance)
    note = f"{check}; {note}" if check and note else check or note
    missed = s.missing_note  # '12 samples missed (a 120 ms stall); not used for learning'
    note = f"{note}; {missed}" if missed and note else missed or note
    c = None if u is None else u.clinical
    k = "" if c is None else k_cell(c.k_shown, c.k_se, c.k_uncertain)
    # the bank's model, as stored for the history: the live and history tables agree
    movement = "" if u is None else movement_cell(u.params.T, period_s, u.switched)
    return (
        str(s.index),
        s.status,
        f"{seconds(s.samples, period_s):.1f}",
        "" if u is None else _rms(u.error_reference, s.samples),
        "" if s.error_intent is None else _rms(s.error_intent, s.samples),
        k,
        movement,
        note,
    )


# --- multi-joint sessions (issue 25): one k, one error, one model per joint ----------------
def joints_effort_text(summary: TrialSummary | None, joints: tuple[str, ...]) -> str:
    """'Patient's own effort k: shoulder 0.40 ± <0.01 · elbow 0.30 ± 0.02 · wrist 0.50'."""
    if summary is None or not summary.joints or all(j.k_shown is None for j in summary.joints):
        return f"{K_LABEL} per joint ({', '.join(joints)}): measured after the first trial."
    cells = [
        f"{j.joint} {k_cell(j.k_shown, j.k_se, j.k_uncertain)}"
        for j in summary.joints
        if j.k_shown is not None
    ]
    return f"{K_LABEL}: " + " · ".join(cells)


def joints_model_text(summary: TrialSummary | None, period_s: float) -> str:
    """The movement duration of each joint's selected model (its ζ, ω stay in the export)."""
    if summary is None or summary.update is None:
        return "Selected models: none yet (after the first complete trial)"
    parts = [
        f"{j.joint} {seconds(u.model.T, period_s):.2f} s"
        for j, u in zip(summary.joints, summary.update.joints, strict=True)
    ]
    return f"Selected models after trial {summary.index}: movement " + " · ".join(parts)


def joint_trial_cells(s: TrialSummary, period_s: float) -> tuple[str, ...]:
    """The live trial table's row of a multi-joint trial (columns: `joint_trial_columns`):
    per joint its RMS error against the intended movement [°] and its k."""
    note = "voluntary only" if s.voluntary else ""
    if s.abort_kind:
        note = abort_sentence(s.abort_kind)
    checks = [j.joint for j in s.joints if j.check_trial]
    if checks and not s.voluntary:
        note = (
            f"check trial ({', '.join(checks)}); {note}"
            if note
            else f"check trial ({', '.join(checks)})"
        )
    missed = s.missing_note
    note = f"{note}; {missed}" if missed and note else missed or note
    cells = []
    for j in s.joints:
        rms = _rms(j.error_intent, s.samples)
        k = "" if j.k_shown is None else k_cell(j.k_shown, j.k_se, j.k_uncertain)
        cells.append(" ".join(x for x in (rms, f"k {k}" if k else "") if x))
    return (str(s.index), s.status, f"{seconds(s.samples, period_s):.1f}", *cells, note)
