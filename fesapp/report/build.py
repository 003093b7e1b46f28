"""The report model built from one stored session (`Repository.load_session`): the per-trial
values, the stimulation totals, the configuration summary and the session summary, as
`fesapp.report.model` defines them.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np

from fesapp.report.dose import by_sample
from fesapp.report.effort import trial_effort
from fesapp.report.joints import JointInfo, session_joints, trial_joints
from fesapp.report.model import (
    INTENTION_SIGNAL,
    CandidateInfo,
    ChannelLimitInfo,
    EventInfo,
    FittedModel,
    LimitsInfo,
    SessionReport,
    StimulationTotals,
    Summary,
    TrialReport,
)
from fesapp.report.record import EMPTY_RECORD, ClinicalRecord, trial_doses
from fesapp.report.rig_info import rig_lines
from fesapp.store.models import TherapySession, Trial
from fesapp.units import period_of

CONFIG_KEYS = ("task", "grid", "Q", "dwell", "modes", "hardware")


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
    on = by_sample(pw) > 0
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
    # the rig and its devices in words (the raw "rig" entry follows among the other keys)
    names = {
        "Rig": "rig in use",
        "Stimulator": "stimulator identity",
        "Encoder": "encoder identity",
    }
    rows.extend((names[label], text) for label, text in rig_lines(config))
    rows.extend(
        (key, summarize_value(config[key])) for key in sorted(config) if key not in CONFIG_KEYS
    )
    return tuple(rows)


def _signals(trial: Trial) -> dict[str, np.ndarray]:
    return {sig.name: sig.array() for sig in trial.signals}


def _fitted(trial: Trial) -> FittedModel | None:
    """The trial's stored fitted model (clinical mode, migration 0008), or None."""
    if getattr(trial, "fitted_T", None) is None:
        return None
    return FittedModel(
        trial.fitted_zeta, trial.fitted_omega, trial.fitted_k, trial.fitted_k_se,
        trial.fitted_T, trial.fitted_delay_ms,
    )  # fmt: skip


def _trial_report(
    trial: Trial,
    bank: Mapping[int, CandidateInfo],
    events: Counter[int | None],
    voluntary: set[int] | None = None,
    missing_use: Mapping[int | None, str] | None = None,
    joints: tuple[JointInfo, ...] = (),
) -> TrialReport:
    signals = _signals(trial)
    rows = list(getattr(trial, "joints", None) or ())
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
        missing_samples=getattr(trial, "missing_samples", None),
        missing_gap_ms=getattr(trial, "missing_gap_ms", None),
        missing_use=(missing_use or {}).get(trial.trial_index),
        fitted=_fitted(trial),
        joints=trial_joints(rows, joints, signals, trial.n_samples, bank) if rows else (),
    )


def _summary(trials: tuple[TrialReport, ...], events: tuple[EventInfo, ...]) -> Summary:
    aborted = tuple((t.index, t.abort_reason or "") for t in trials if t.status == "aborted")
    final = None
    for t in trials:
        if t.status == "complete" and (t.error_reference is not None or t.error_intent is not None):
            final = t
    last = None  # the last trial with a model: its fitted one (clinical), or bank candidate
    for t in trials:
        if t.model is not None:
            last = t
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
        selected=None if last is None else last.model,
        n_switches=sum(t.switched for t in trials),
        stimulation=_combine([t.stimulation for t in trials]),
        events_by_kind=tuple(sorted(kinds.items())),
        bank_candidate=None if last is None or last.fitted is None else last.selected,
    )


def build_report(session: TherapySession, record: ClinicalRecord = EMPTY_RECORD) -> SessionReport:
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
    missing_use = {
        e.trial_index: str(e.detail.get("learning"))
        for e in events
        if e.kind == "note" and e.detail.get("role") == "missing-samples"
    }
    config = dict(session.config or {})
    rows = [j for t in session.trials for j in t.joints]
    joints = session_joints(config, rows, session.candidates)
    trials = tuple(
        _trial_report(t, bank, per_trial, marked or None, missing_use, joints)
        for t in session.trials
    )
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
            ChannelLimitInfo(
                c.channel,
                c.max_current_ma,
                c.max_pulse_width_us,
                c.angle_min_rad,
                c.angle_max_rad,
                c.joint,
            )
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
        joints=joints,
    )
