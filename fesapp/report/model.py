"""The report model: plain, immutable values built from one stored session.

Everything a writer shows comes from here, and everything here comes from
`Repository.load_session` (through `fesapp.report.build.build_report`), which has no path to
the identity table: the patient appears only by pseudonym code.

Definitions used in every format:
- duration_s: `ended_at - started_at` of the trial (wall clock, as stored).
- Stimulation totals come from the stored per-sample signals `pulse_width_us` and `current_ma`
  (one row per control sample, one column per stimulation channel of the session's map).
  total_charge_nc = sum over samples and channels of pulse_width_us * current_ma; one pulse of
  w us at I mA carries w*I nC, so this is the charge of one pulse per control sample at that
  sample's setting. The pulses actually delivered follow the stimulation frequency, not the
  control rate: multiply by (frequency * sample period) for the delivered charge.
- Errors: stored as the paper's 2-norm over a trial's samples in radians (JSON keeps it);
  clinical formats show the RMS error in degrees, rms = norm / sqrt(samples x columns).
- The intended movement (paper B* r~) is not a stored signal; reports say so and show the
  selected reference instead. Nothing is estimated in its place.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fesapp.missing_wording import missing_sentence
from fesapp.report.dose import Dose
from fesapp.report.effort import NO_EFFORT, TrialEffort, session_effort_sentence
from fesapp.report.record import EMPTY_RECORD, ClinicalRecord
from fesapp.units import rms_deg

INTENTION_SIGNAL = "intention"  # stored only where known (simulated patients, mock rigs)
INTENTION_NOTE = (
    "The intended movement (B* r~) is not stored for this session; the figures show the "
    "selected reference in its place. Errors against the intention are shown only where stored."
)
CHARGE_NOTE = (
    "Total charge = sum over control samples and channels of pulse width [us] x current [mA] "
    "(1 us x 1 mA = 1 nC), shown in uC: one pulse per control sample at that sample's setting. "
    "Delivered charge = this x stimulation frequency x sample period."
)


@dataclass(frozen=True)
class CandidateInfo:
    """One candidate of the session's bank: zeta, omega [rad/s], k, T [samples]."""

    index: int
    zeta: float
    omega: float
    k: float
    T: int


@dataclass(frozen=True)
class FittedModel:
    """Clinical mode: the model the clinical fit found after a trial, which the controller of
    the next trial is built on (migration 0008): zeta, omega [rad/s], k with its standard error
    (None: not reported for this k), T [samples], the identified input delay [ms]. The bank
    candidate of the trial is only the grid model nearest to it."""

    zeta: float
    omega: float
    k: float
    k_se: float | None
    T: int
    delay_ms: float | None


@dataclass(frozen=True)
class ChannelLimitInfo:
    channel: int
    max_current_ma: float
    max_pulse_width_us: float
    # its joint's own angle window [rad] (migration 0010); None: the version's applies
    angle_min_rad: float | None = None
    angle_max_rad: float | None = None
    # the joint its muscle moves, whose window that is (migration 0011); None: names none
    joint: str | None = None


@dataclass(frozen=True)
class LimitsInfo:
    """The limits version the session ran under."""

    version: int
    created_at: dt.datetime
    max_frequency_hz: float
    max_pulse_width_step_us: float
    angle_min_rad: float
    angle_max_rad: float
    max_trial_s: float
    max_session_s: float
    channels: tuple[ChannelLimitInfo, ...]


@dataclass(frozen=True)
class StimulationTotals:
    """Stimulation of one trial or of the session; None where no stimulation was recorded."""

    max_pulse_width_us: float | None
    max_current_ma: float | None
    total_charge_nc: float | None
    stimulated_samples: int  # samples in which any channel had a pulse width > 0


@dataclass(frozen=True)
class EventInfo:
    id: int
    at: dt.datetime
    trial_index: int | None
    trial_time_s: float | None
    kind: str
    detail: Mapping[str, Any]


@dataclass(frozen=True)
class TrialReport:
    index: int
    status: str
    abort_reason: str | None
    selected: CandidateInfo | None
    switched: bool
    error_reference: float | None
    error_intent: float | None
    started_at: dt.datetime
    ended_at: dt.datetime
    duration_s: float
    n_samples: int
    stimulation: StimulationTotals
    signals: Mapping[str, np.ndarray]  # read-only arrays, axis 0 = time
    residual: np.ndarray | None
    n_events: int
    is_voluntary: bool | None = None  # from the trial's role event; None: older sessions
    dose: Dose | None = None  # this trial's share of the session dose (delivered charge)
    effort: TrialEffort = NO_EFFORT  # the patient's own effort k after it, its assistance
    # the control deadlines the loop missed (migration 0007; None before it), the longest run
    # [ms], and what learning did with the trial ("interpolated", "not used"; from its event)
    missing_samples: int | None = None
    missing_gap_ms: float | None = None
    missing_use: str | None = None
    # clinical mode: the fitted model the controller used after the trial (None in paper mode,
    # without a fit, and before migration 0008); `selected` stays the bank candidate
    fitted: FittedModel | None = None
    # multi-joint sessions (migration 0009): one report per joint (fesapp.report.joints); ()
    joints: tuple[Any, ...] = ()

    @property
    def model(self) -> FittedModel | CandidateInfo | None:
        """The controller's model after the trial: the fitted one where stored, else the
        selected bank candidate (paper mode, as the paper)."""
        return self.selected if self.fitted is None else self.fitted

    @property
    def missing_note(self) -> str:
        """'12 samples missed (a 120 ms stall); not used for learning', or ''."""
        return missing_sentence(self.missing_samples, self.missing_gap_ms, self.missing_use)

    @property
    def voluntary(self) -> bool:
        """A voluntary-only calibration trial: marked by the session (a redo after an aborted
        trial 0 has a later index); sessions stored before the marking: trial 0."""
        return self.index == 0 if self.is_voluntary is None else self.is_voluntary

    @property
    def error_columns(self) -> int:
        """Columns of the angle signals the error norms run over (one per joint output)."""
        ref = self.signals.get("reference")
        return 1 if ref is None or ref.ndim == 1 else int(np.prod(ref.shape[1:]))

    @property
    def rms_error_reference_deg(self) -> float | None:
        """The error against the selected reference as an RMS in degrees."""
        return rms_deg(self.error_reference, self.n_samples, self.error_columns)

    @property
    def rms_error_intent_deg(self) -> float | None:
        return rms_deg(self.error_intent, self.n_samples, self.error_columns)

    @property
    def label(self) -> str:
        text = f"trial {self.index}"
        if self.voluntary:
            text += " (voluntary)"
        if self.status != "complete":
            text += f" ({self.status})"
        return text


@dataclass(frozen=True)
class Summary:
    n_trials: int
    n_complete: int
    n_aborted: int
    aborted: tuple[tuple[int, str], ...]  # (trial index, reason)
    final_trial: int | None  # last complete trial with an error value
    final_error_reference: float | None
    final_error_intent: float | None
    final_rms_reference_deg: float | None
    final_rms_intent_deg: float | None
    # the controller's model after the last trial that had one: the fitted model in clinical
    # mode (where stored), else the bank candidate (paper mode, as the paper)
    selected: FittedModel | CandidateInfo | None
    n_switches: int
    stimulation: StimulationTotals
    events_by_kind: tuple[tuple[str, int], ...]  # sorted by kind
    # clinical mode: the bank candidate of that trial (nearest the fitted model); None in
    # paper mode, where `selected` is the bank candidate (and not written to the JSON)
    bank_candidate: CandidateInfo | None = None

    @property
    def fitted(self) -> bool:
        return isinstance(self.selected, FittedModel)


@dataclass(frozen=True)
class SessionReport:
    session_id: int
    patient_code: str
    therapist: str
    started_at: dt.datetime
    ended_at: dt.datetime | None
    status: str
    end_reason: str | None
    config: Mapping[str, Any]
    config_summary: tuple[tuple[str, str], ...]
    limits: LimitsInfo
    candidates: tuple[CandidateInfo, ...]
    trials: tuple[TrialReport, ...]
    events: tuple[EventInfo, ...]
    summary: Summary
    intention_recorded: bool
    period_s: float = 0.01  # the control sample period (config task Ts)
    dose: Dose | None = None  # fesapp.report.dose: stimulated trials and time, charge in uC
    record: ClinicalRecord = EMPTY_RECORD  # ratings, notes, chart (fesapp.report.record)
    # multi-joint sessions: the joints (fesapp.report.joints.JointInfo); () for single-joint
    joints: tuple[Any, ...] = ()

    @property
    def fitted(self) -> bool:
        """The session stored fitted models (clinical mode with the fit, since migration 0008):
        its exports show them and keep the bank candidates beside them."""
        return any(t.fitted is not None for t in self.trials)

    @property
    def effort_sentence(self) -> str:
        """The patient's own effort k at the end of the session, as a plain sentence (in a
        multi-joint session each joint's)."""
        joints = [
            (t.index, [(j.info.joint, j.effort.k_shown, j.effort.k_se, j.effort.k_uncertain)
                       for j in t.joints])
            for t in self.trials
        ]  # fmt: skip
        return session_effort_sentence(
            [(t.index, t.effort) for t in self.trials], joints if self.joints else ()
        )

    @property
    def title(self) -> str:
        return f"FES session {self.session_id} - patient {self.patient_code}"
