"""The report model: plain, immutable values built from one stored session.

Everything a writer shows comes from here, and everything here comes from
`Repository.load_session`, which has no path to the identity table: the patient appears only by
pseudonym code.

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

import dataclasses
import datetime as dt
import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fesapp.report.dose import Dose
from fesapp.report.effort import NO_EFFORT, TrialEffort, session_effort_sentence, trial_effort
from fesapp.report.record import EMPTY_RECORD, ClinicalRecord, trial_doses
from fesapp.store.models import TherapySession, Trial
from fesapp.units import period_of, rms_deg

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
CONFIG_KEYS = ("task", "grid", "Q", "dwell", "modes", "hardware")


@dataclass(frozen=True)
class CandidateInfo:
    """One candidate of the session's bank: zeta, omega [rad/s], k, T [samples]."""

    index: int
    zeta: float
    omega: float
    k: float
    T: int


@dataclass(frozen=True)
class ChannelLimitInfo:
    channel: int
    max_current_ma: float
    max_pulse_width_us: float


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
    selected: CandidateInfo | None  # the model selected in the last trial that had one
    n_switches: int
    stimulation: StimulationTotals
    events_by_kind: tuple[tuple[str, int], ...]  # sorted by kind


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

    @property
    def effort_sentence(self) -> str:
        """The patient's own effort k at the end of the session, as a plain sentence."""
        return session_effort_sentence([(t.index, t.effort) for t in self.trials])

    @property
    def title(self) -> str:
        return f"FES session {self.session_id} - patient {self.patient_code}"


def stimulation_totals(
    pulse_width_us: np.ndarray | None, current_ma: np.ndarray | None
) -> StimulationTotals:
    """Totals of per-sample pulse widths and currents (same shape); see the module docstring."""
    if pulse_width_us is None or current_ma is None:
        return StimulationTotals(None, None, None, 0)
    pw_raw, cur_raw = np.asarray(pulse_width_us), np.asarray(current_ma)
    pw, cur = pw_raw.astype(float), cur_raw.astype(float)  # float: no integer overflow
    if pw.shape != cur.shape:
        raise ValueError(f"pulse width {pw.shape} and current {cur.shape} differ in shape")
    if pw.size == 0:
        return StimulationTotals(0, 0, 0.0, 0)
    on = pw.reshape(len(pw), -1) > 0
    return StimulationTotals(
        max_pulse_width_us=pw_raw.max().item(),  # stays an int for integer signals
        max_current_ma=cur_raw.max().item(),
        total_charge_nc=float(np.sum(pw * cur)),
        stimulated_samples=int(on.any(axis=1).sum()),
    )


def _combine(totals: list[StimulationTotals]) -> StimulationTotals:
    def top(values: list[float | None]) -> float | None:
        present = [v for v in values if v is not None]
        return max(present) if present else None

    charges = [t.total_charge_nc for t in totals if t.total_charge_nc is not None]
    return StimulationTotals(
        max_pulse_width_us=top([t.max_pulse_width_us for t in totals]),
        max_current_ma=top([t.max_current_ma for t in totals]),
        total_charge_nc=float(sum(charges)) if charges else None,
        stimulated_samples=sum(t.stimulated_samples for t in totals),
    )


def summarize_value(value: Any, width: int = 6) -> str:
    """A short text of a configuration value: long lists as 'n values, min..max'."""
    if isinstance(value, Mapping):
        return "; ".join(f"{k}: {summarize_value(value[k], width)}" for k in sorted(value))
    if isinstance(value, list | tuple):
        numbers = [v for v in value if isinstance(v, int | float) and not isinstance(v, bool)]
        if len(value) > width and len(numbers) == len(value):
            return f"{len(value)} values, {min(numbers):g}..{max(numbers):g}"
        return "[" + ", ".join(summarize_value(v, width) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _clinical_rows(config: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The task as a therapist states it: target angle in degrees, durations in seconds."""
    task = config.get("task")
    if not isinstance(task, Mapping):
        return []
    period = period_of(config)
    rows = []
    target = task.get("target_rad", (task.get("kernel_rad") or [None])[0])
    if isinstance(target, int | float):
        rows.append(("target angle", f"{math.degrees(target):.1f}°"))
    N = task.get("N")
    if isinstance(N, int):
        rows.append(("trial length", f"{N * period:g} s ({N} samples of {period * 1e3:g} ms)"))
    durations = task.get("durations_samples") or (config.get("grid") or {}).get("T")
    if isinstance(durations, list) and durations:
        text = ", ".join(f"{d * period:g}" for d in durations if isinstance(d, int | float))
        rows.append(("movement durations T", f"{text} s"))
    return rows


def _config_summary(config: Mapping[str, Any], bank_size: int) -> tuple[tuple[str, str], ...]:
    rows = _clinical_rows(config) + [
        (key, summarize_value(config[key]) if key in config else "not recorded")
        for key in CONFIG_KEYS
    ]
    rows.append(("candidate bank", f"{bank_size} candidates"))
    rows.extend(
        (key, summarize_value(config[key])) for key in sorted(config) if key not in CONFIG_KEYS
    )
    return tuple(rows)


def _signals(trial: Trial) -> dict[str, np.ndarray]:
    return {sig.name: sig.array() for sig in trial.signals}


def _trial_report(
    trial: Trial,
    bank: Mapping[int, CandidateInfo],
    events: Counter[int | None],
    voluntary: set[int] | None = None,
) -> TrialReport:
    signals = _signals(trial)
    selected = None if trial.selected_candidate is None else bank[trial.selected_candidate]
    return TrialReport(
        index=trial.trial_index,
        status=trial.status,
        abort_reason=trial.abort_reason,
        selected=selected,
        switched=bool(trial.switched),
        error_reference=trial.error_reference,
        error_intent=trial.error_intent,
        started_at=trial.started_at,
        ended_at=trial.ended_at,
        duration_s=(trial.ended_at - trial.started_at).total_seconds(),
        n_samples=trial.n_samples,
        stimulation=stimulation_totals(signals.get("pulse_width_us"), signals.get("current_ma")),
        signals=signals,
        residual=None if trial.residual is None else trial.residual.array(),
        n_events=events[trial.trial_index],
        is_voluntary=None if voluntary is None else trial.trial_index in voluntary,
        effort=trial_effort(trial),
    )


def _summary(trials: tuple[TrialReport, ...], events: tuple[EventInfo, ...]) -> Summary:
    aborted = tuple((t.index, t.abort_reason or "") for t in trials if t.status == "aborted")
    final = None
    for t in trials:
        if t.status == "complete" and (t.error_reference is not None or t.error_intent is not None):
            final = t
    selected = None
    for t in trials:
        if t.selected is not None:
            selected = t.selected
    kinds = Counter(e.kind for e in events)
    return Summary(
        n_trials=len(trials),
        n_complete=sum(t.status == "complete" for t in trials),
        n_aborted=len(aborted),
        aborted=aborted,
        final_trial=None if final is None else final.index,
        final_error_reference=None if final is None else final.error_reference,
        final_error_intent=None if final is None else final.error_intent,
        final_rms_reference_deg=None if final is None else final.rms_error_reference_deg,
        final_rms_intent_deg=None if final is None else final.rms_error_intent_deg,
        selected=selected,
        n_switches=sum(t.switched for t in trials),
        stimulation=_combine([t.stimulation for t in trials]),
        events_by_kind=tuple(sorted(kinds.items())),
    )


def build_report(
    session: TherapySession, record: ClinicalRecord = EMPTY_RECORD
) -> SessionReport:
    """The report of a session loaded with `Repository.load_session` (identity never read),
    with its clinical record (`fesapp.report.record.clinical_record`)."""
    candidates = tuple(
        CandidateInfo(c.candidate_index, c.zeta, c.omega, c.k, c.T) for c in session.candidates
    )
    bank = {c.index: c for c in candidates}
    events = tuple(
        EventInfo(e.id, e.at, e.trial_index, e.trial_time_s, e.kind, dict(e.detail or {}))
        for e in session.events
    )
    per_trial = Counter(e.trial_index for e in events)
    marked = {
        e.trial_index for e in events if e.kind == "note" and e.detail.get("role") == "voluntary"
    }
    trials = tuple(_trial_report(t, bank, per_trial, marked or None) for t in session.trials)
    config = dict(session.config or {})
    dose, doses = trial_doses(config, [t.signals for t in trials])
    trials = tuple(dataclasses.replace(t, dose=d) for t, d in zip(trials, doses, strict=True))
    lim = session.limits
    limits = LimitsInfo(
        version=lim.version,
        created_at=lim.created_at,
        max_frequency_hz=lim.max_frequency_hz,
        max_pulse_width_step_us=lim.max_pulse_width_step_us,
        angle_min_rad=lim.angle_min_rad,
        angle_max_rad=lim.angle_max_rad,
        max_trial_s=lim.max_trial_s,
        max_session_s=lim.max_session_s,
        channels=tuple(
            ChannelLimitInfo(c.channel, c.max_current_ma, c.max_pulse_width_us)
            for c in lim.channels
        ),
    )
    return SessionReport(
        session_id=session.id,
        patient_code=session.patient.code,
        therapist=session.therapist.username,
        started_at=session.started_at,
        ended_at=session.ended_at,
        status=session.status,
        end_reason=session.end_reason,
        config=config,
        config_summary=_config_summary(config, len(candidates)),
        limits=limits,
        candidates=candidates,
        trials=trials,
        events=events,
        summary=_summary(trials, events),
        intention_recorded=any(INTENTION_SIGNAL in t.signals for t in trials),
        period_s=period_of(config),
        dose=dose,
        record=record,
    )
