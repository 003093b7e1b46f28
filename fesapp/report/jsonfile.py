"""JSON export: everything stored about the session, in one file `session-<id>.json`.

Keys are sorted, one value per line (indent 1), UTF-8, a final newline. Times are ISO 8601 UTC.
Values are the stored SI values (angles in rad, errors as the paper's 2-norm in rad, charge in
nC), with the RMS errors in degrees added per trial for reading. The clinical record (comfort
ratings and notes, the session chart) and the dose (`fesapp.report.dose`, charge in uC) are in
`clinical_record` and `dose`, and per trial in `comfort_rating`, `comfort_note` and
`delivered_charge_uc`. Per trial `missing_samples` counts the control deadlines the real-time
loop missed (a stall of the computer): their angles are null, the later samples are not shifted,
and `missing_samples_note` says what learning did with the trial.
Clinical mode with the fit (migration 0008): a trial's `selected` and the summary's `selected`
are the fitted model the controller used (zeta, omega, k, k_se, T in samples, delay_ms),
`selected_model` says "fitted model" (or "bank candidate" where a trial had no fit), and the
bank candidate nearest it is `bank_candidate` (its index stays `selected_candidate`). Paper-mode
sessions (and sessions stored before 0008) have none of these keys: their export is unchanged,
`selected` is the bank candidate, as in the paper.
Multi-joint sessions (migration 0009) add `joints` (the session's joints: index, name, channel,
muscle, sensor, movement, heading, their bank's candidate indices) and per trial `joints`: per
joint its name, channel, muscle, the error norms [rad] and RMS errors [deg] over its own samples,
its selected candidate and model (`selected`, `selected_model`, `bank_candidate` as above), the
patient's own effort k of that joint (`k_shown`, `k_se`, `k_uncertain`, `k_measured_trial`,
`stim_effect`) and its columns of the trial's (n, o) signals under `signals`, missing samples
null; and the summary's `joints`: per joint its RMS errors in the final trial (`final_trial`:
the last complete one with a joint's error), its controller's last model (`selected`,
`selected_model`, `selected_after_trial`) and the patient's last k (`k_shown`, `k_se`,
`k_uncertain`, `k_after_trial`). A multi-joint trial's own errors (and the summary's) run over
every joint's samples; its model and k are its joints' (null at the trial).
Single-joint sessions have none of these keys.
Signals keep their stored dtype and shape: `{"dtype": "<f8", "shape": [n, m], "values": [...]}`
with nested lists; float32 values are written as the shortest decimal that reads back to the same
float32, non-finite values as null. The configuration is the stored JSON, unchanged.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from fesapp.report.dose import Dose
from fesapp.report.joints import JointInfo, JointSummary, JointTrialReport, joint_summaries
from fesapp.report.model import (
    CHARGE_NOTE,
    INTENTION_NOTE,
    CandidateInfo,
    FittedModel,
    SessionReport,
    TrialReport,
)
from fesapp.report.output import Steps, write_text
from fesapp.report.record import DOSE_NOTE, ClinicalRecord
from fesapp.report.render import GENERATOR, exact, exact_list, generated_at, iso

FORMAT_NAME = "fesapp-session-export"
FORMAT_VERSION = 1


def _plain(value: Any) -> Any:
    """Dataclasses, datetimes, numpy values and tuples as JSON values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return exact_list(value)
    if hasattr(value, "isoformat"):
        return iso(value)
    return exact(value)


def _signal(values: np.ndarray) -> dict[str, Any]:
    return {"dtype": values.dtype.str, "shape": list(values.shape), "values": exact_list(values)}


def _dose(dose: Dose | None) -> dict[str, Any] | None:
    if dose is None:
        return None
    return {**_plain(dose), "total_charge_uc": exact(dose.total_charge_uc)}


def _model_name(t: TrialReport) -> str | None:
    if t.model is None:
        return None
    return "bank candidate" if t.fitted is None else "fitted model"


def _trial(t: TrialReport, record: ClinicalRecord, fitted: bool) -> dict[str, Any]:
    """One trial; `fitted`: the session stored fitted models (clinical mode with the fit)."""
    rating = record.rating_of(t.index)
    clinical = (
        {
            "selected": _plain(t.model),
            "selected_model": _model_name(t),
            "bank_candidate": _plain(t.selected),
        }
        if fitted
        else {}
    )
    return {
        "comfort_rating": None if rating is None else rating.rating,
        "comfort_note": None if rating is None else rating.note,
        "delivered_charge_uc": None if t.dose is None else exact(t.dose.total_charge_uc),
        "trial_index": t.index,
        "voluntary": t.voluntary,
        "status": t.status,
        "abort_reason": t.abort_reason,
        "selected_candidate": None if t.selected is None else t.selected.index,
        "selected": _plain(t.selected),
        "switched": t.switched,
        "error_reference": exact(t.error_reference),
        "error_intent": exact(t.error_intent),
        "rms_error_reference_deg": exact(t.rms_error_reference_deg),
        "rms_error_intent_deg": exact(t.rms_error_intent_deg),
        "started_at": iso(t.started_at),
        "ended_at": iso(t.ended_at),
        "duration_s": exact(t.duration_s),
        "n_samples": t.n_samples,
        "n_events": t.n_events,
        "stimulation": _plain(t.stimulation),
        "residual": None if t.residual is None else _signal(t.residual),
        "signals": {name: _signal(values) for name, values in t.signals.items()},
        "patient_effort": _plain(t.effort),  # clinical mode; all None where not recorded
        # missed control deadlines: their angles are null in `signals` (None: not recorded)
        "missing_samples": t.missing_samples,
        "missing_gap_ms": exact(t.missing_gap_ms),
        "missing_samples_note": t.missing_note or None,
    } | clinical


def _joint_info(j: JointInfo) -> dict[str, Any]:
    return _plain(j) | {"title": j.title}


def _joint(j: JointTrialReport) -> dict[str, Any]:
    """One joint of a trial: its engine's values and its columns of the signals."""
    e = j.effort
    return {
        "joint_index": j.info.index,
        "joint": j.info.joint,
        "channel": j.info.channel,
        "muscle": j.info.muscle,
        "sensor": j.info.sensor,
        "error_reference": exact(j.error_reference),
        "error_intent": exact(j.error_intent),
        "rms_error_reference_deg": exact(j.rms_error_reference_deg),
        "rms_error_intent_deg": exact(j.rms_error_intent_deg),
        "selected_candidate": None if j.selected is None else j.selected.index,
        "selected": _plain(j.model),
        "selected_model": _model_kind(j.model),
        "bank_candidate": _plain(j.selected),
        "k_shown": exact(e.k_shown),
        "k_se": exact(e.k_se),
        "k_uncertain": e.k_uncertain,
        "k_measured_trial": e.k_measured_trial,
        "stim_effect": exact(e.stim_effect),
        "signals": {name: _signal(values) for name, values in j.signals.items()},
    }


def _joint_summary(j: JointSummary) -> dict[str, Any]:
    """One joint at the end of a multi-joint session (the summary's `joints`)."""
    e = j.effort
    return {
        "joint_index": j.info.index,
        "joint": j.info.joint,
        "final_trial": j.final_trial,
        "final_rms_reference_deg": exact(j.final_rms_reference_deg),
        "final_rms_intent_deg": exact(j.final_rms_intent_deg),
        "selected": _plain(j.model),
        "selected_model": _model_kind(j.model),
        "selected_after_trial": j.model_trial,
        "k_shown": None if e is None else exact(e.k_shown),
        "k_se": None if e is None else exact(e.k_se),
        "k_uncertain": None if e is None else e.k_uncertain,
        "k_after_trial": j.effort_trial,
    }


def _model_kind(model: FittedModel | CandidateInfo | None) -> str | None:
    if model is None:
        return None
    return "fitted model" if isinstance(model, FittedModel) else "bank candidate"


def _summary(r: SessionReport) -> dict[str, Any]:
    summary = _plain(r.summary)
    if r.joints:  # multi-joint: each joint's final errors, model and k (single-joint: none)
        summary["joints"] = [_joint_summary(j) for j in joint_summaries(r)]
    if not r.fitted:  # paper mode: no fitted model, `selected` is the bank candidate
        del summary["bank_candidate"]
    else:
        summary["selected_model"] = (
            None if r.summary.selected is None
            else "fitted model" if r.summary.fitted else "bank candidate"
        )  # fmt: skip
    return summary


def document(report: SessionReport) -> dict[str, Any]:
    """The whole export as a JSON-ready dict."""
    r = report
    doc = {
        "export": {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "generator": GENERATOR,
            "generated_at": iso(generated_at()),
        },
        "session": {
            "id": r.session_id,
            "patient_code": r.patient_code,
            "therapist": r.therapist,
            "started_at": iso(r.started_at),
            "ended_at": iso(r.ended_at),
            "status": r.status,
            "end_reason": r.end_reason,
            "config": r.config,
        },
        "limits": _plain(r.limits),
        "candidates": _plain(r.candidates),
        "trials": [_trial(t, r.record, r.fitted) for t in r.trials],
        "dose": _dose(r.dose),
        "clinical_record": _plain(r.record),
        "events": _plain(r.events),
        "summary": _summary(r),
        "notes": {
            "intention_recorded": r.intention_recorded,
            "intention": None if r.intention_recorded else INTENTION_NOTE,
            "charge": CHARGE_NOTE,
            "dose": DOSE_NOTE,
            "patient_effort": r.effort_sentence,
        },
    }
    if r.joints:  # multi-joint: per joint beside the trial's values (single-joint: unchanged)
        doc["joints"] = [_joint_info(j) for j in r.joints]
        for trial, t in zip(doc["trials"], r.trials, strict=True):
            trial["joints"] = [_joint(j) for j in t.joints]
    return doc


def dumps(report: SessionReport) -> str:
    return (
        json.dumps(document(report), sort_keys=True, indent=1, ensure_ascii=False, allow_nan=False)
        + "\n"
    )


def steps(report: SessionReport) -> int:
    return 1


def write(report: SessionReport, out_dir: Path, tracker: Steps) -> list[Path]:
    path = write_text(out_dir / f"session-{report.session_id}.json", dumps(report))
    tracker.advance(path.name)
    return [path]
