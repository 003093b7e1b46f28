"""CSV export: four files, UTF-8, comma-separated, '\\n' line ends, a header row each.

Every header names its unit (`_deg`, `_s`, `_us`, `_ma`, `_uc`, `_rad_per_s`); angles are in
degrees, as a therapist reads them (the JSON export keeps the stored radians exactly).

- `session-<id>-trials.csv`: one row per trial (metrics): session_id, patient_code,
  trial_index, status, abort_reason, selected_candidate, then that bank candidate's parameters,
  the controller's model (its k is a grid value, not the patient's effort, which is k_shown):
  model_zeta, model_omega_rad_per_s, model_k, model_T_s, model_T_samples; switched (0/1),
  rms_error_reference_deg, rms_error_intent_deg, the paper's error
  2-norms error_reference_norm_rad and error_intent_norm_rad, started_at, ended_at,
  duration_s, n_samples, max_pulse_width_us, max_current_ma, total_charge_uc,
  stimulated_samples, n_events, delivered_charge_uc (the dose's definition; empty when the
  stimulation frequency is not stored), comfort_rating_nrs (0-10 numeric rating scale) and
  comfort_note (empty: not rated), then the patient's own effort k after the trial (clinical
  mode; empty in paper mode and before fesapp recorded it): k_shown, k_standard_error,
  k_uncertain (0/1), k_measured_on_trial, check_trial (0/1), assistance_fraction (of the
  learned input applied; a check trial applies less than 1), stimulation_effect (the fitted
  muscle input per unit of the calibrated stimulation map, 1 = as calibrated; empty before a
  stimulated trial measured it), missing_samples, missing_gap_ms, missing_samples_note, then
  the fitted model the controller used after the trial (clinical mode with the fit; empty in
  paper mode, where the model_* columns are the controller's model, as in the paper):
  fitted_model_zeta, fitted_model_omega_rad_per_s, fitted_model_k,
  fitted_model_k_standard_error (empty: not reported for this k), fitted_model_T_s,
  fitted_model_T_samples, fitted_model_delay_ms (the identified input delay). In clinical
  mode the model_* columns are the bank candidate nearest the fitted model.
- `session-<id>-signals.csv`: per-sample signals in WIDE format, one row per (trial, sample):
  trial_index, sample, then one column per signal, named with its unit (angles as
  `angle_deg`, `reference_deg`, ...; the model input as `applied_input_model_units`); a signal
  with several columns (e.g. pulse width per stimulation channel) gives `name[j]` columns,
  j = 0.. in the session's channel order. A value a trial does not have is empty.
- `session-<id>-joints.csv` (multi-joint sessions only, migration 0009): one row per trial and
  joint: session_id, patient_code, trial_index, status, joint_index, joint, channel, muscle,
  sensor, that joint's rms_error_reference_deg, rms_error_intent_deg, error norms [rad], its
  selected_candidate and that candidate's model_* columns, the patient's own effort k of that
  joint (k_shown, k_standard_error, k_uncertain, k_measured_on_trial, stimulation_effect), its
  channel's max_pulse_width_us and max_current_ma, and its fitted_model_* columns. In the
  signals file of such a session a joint's column is `name[joint]` (e.g. `angle_deg[elbow]`).
  In the trials file of such a session a trial's RMS errors and norms run over every joint's
  samples, and the columns each joint has of its own (selected_candidate, model_*, k_*,
  stimulation_effect, fitted_model_*) are empty: they are in the joints file.
- `session-<id>-record.csv`: the dose and the therapist's record, one row per item: session_id,
  patient_code, item, value, unit (stimulated repetitions and time, max pulse width and current,
  delivered charge per channel and in total, comfort limit, the session chart's fields, comfort
  decisions).
- `session-<id>-events.csv`: one row per safety event: session_id, patient_code, event_id, at,
  trial_index, trial_time_s, kind, description (a sentence), detail (JSON text).

Text cells (patient code, status, abort reason, event kind, description and detail) that a
spreadsheet would run as a formula (first character = + - @, tab or CR) get a leading apostrophe
(OWASP "CSV injection"); numbers are never altered, so "-0.5" stays a number.

Numbers: integers as integers, floats as Python's shortest round-trip repr (float32 as the
shortest decimal of the float32); degrees and uC are converted from the stored SI values.
Empty = not recorded. Charge as defined in `model`.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from fesapp.report.dose import by_sample
from fesapp.report.effort import TrialEffort
from fesapp.report.model import FittedModel, SessionReport
from fesapp.report.output import Steps, write_text
from fesapp.report.render import exact_text, iso
from fesapp.store.models import SIGNAL_NAMES
from fesapp.store.records import RECORD_FIELDS
from fesapp.units import deg_array, seconds, uc
from fesapp.wording import event_sentence

TRIAL_HEADER = (
    "session_id", "patient_code", "trial_index", "status", "abort_reason",
    "selected_candidate", "model_zeta", "model_omega_rad_per_s", "model_k", "model_T_s",
    "model_T_samples", "switched",
    "rms_error_reference_deg", "rms_error_intent_deg", "error_reference_norm_rad",
    "error_intent_norm_rad", "started_at", "ended_at", "duration_s", "n_samples",
    "max_pulse_width_us", "max_current_ma", "total_charge_uc", "stimulated_samples", "n_events",
    "delivered_charge_uc", "comfort_rating_nrs", "comfort_note",
    "k_shown", "k_standard_error", "k_uncertain", "k_measured_on_trial", "check_trial",
    "assistance_fraction", "stimulation_effect", "missing_samples", "missing_gap_ms",
    "missing_samples_note",
    "fitted_model_zeta", "fitted_model_omega_rad_per_s", "fitted_model_k",
    "fitted_model_k_standard_error", "fitted_model_T_s", "fitted_model_T_samples",
    "fitted_model_delay_ms",
)  # fmt: skip
JOINT_HEADER = (
    "session_id", "patient_code", "trial_index", "status", "joint_index", "joint", "channel",
    "muscle", "sensor", "rms_error_reference_deg", "rms_error_intent_deg",
    "error_reference_norm_rad", "error_intent_norm_rad", "selected_candidate", "model_zeta",
    "model_omega_rad_per_s", "model_k", "model_T_s", "model_T_samples", "k_shown",
    "k_standard_error", "k_uncertain", "k_measured_on_trial", "stimulation_effect",
    "max_pulse_width_us", "max_current_ma",
    "fitted_model_zeta", "fitted_model_omega_rad_per_s", "fitted_model_k",
    "fitted_model_k_standard_error", "fitted_model_T_s", "fitted_model_T_samples",
    "fitted_model_delay_ms",
)  # fmt: skip
RECORD_HEADER = ("session_id", "patient_code", "item", "value", "unit")
EVENT_HEADER = (
    "session_id", "patient_code", "event_id", "at", "trial_index", "trial_time_s", "kind",
    "description", "detail",
)  # fmt: skip
# stored signal -> (CSV name with its unit, converted to degrees?)
SIGNAL_COLUMNS: dict[str, tuple[str, bool]] = {
    "time_s": ("time_s", False),
    "reference": ("reference_deg", True),
    "angle": ("angle_deg", True),
    "intention": ("intention_deg", True),
    "voluntary_effort": ("voluntary_effort_deg", True),
    "applied_input": ("applied_input_model_units", False),
    "pulse_width_us": ("pulse_width_us", False),
    "current_ma": ("current_ma", False),
}


def _csv(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue()


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def text_cell(value: str) -> str:
    """`value` made inert for spreadsheets: a leading apostrophe if it could start a formula."""
    return f"'{value}" if value.startswith(FORMULA_STARTS) else value


def _opt(value: object) -> str:
    return "" if value is None else exact_text(value)


def _flag(value: bool | None) -> str:
    return "" if value is None else ("1" if value else "0")


def _effort_cells(e: TrialEffort) -> tuple[str, ...]:
    """Blank where not recorded (paper mode, sessions stored before migration 0005)."""
    return (
        _opt(e.k_shown),
        _opt(e.k_se),
        _flag(e.k_uncertain),
        _opt(e.k_measured_trial),
        _flag(e.check_trial),
        _opt(e.assistance),
        _opt(e.stim_effect),
    )


def trials_csv(r: SessionReport) -> str:
    rows = []
    for t in r.trials:
        c, s = t.selected, t.stimulation
        rating = r.record.rating_of(t.index)
        rows.append(
            (
                str(r.session_id),
                text_cell(r.patient_code),
                str(t.index),
                text_cell(t.status),
                text_cell(t.abort_reason or ""),
                "" if c is None else str(c.index),
                "" if c is None else exact_text(c.zeta),
                "" if c is None else exact_text(c.omega),
                "" if c is None else exact_text(c.k),
                "" if c is None else exact_text(seconds(c.T, r.period_s)),
                "" if c is None else str(c.T),
                "1" if t.switched else "0",
                _opt(t.rms_error_reference_deg),
                _opt(t.rms_error_intent_deg),
                _opt(t.error_reference),
                _opt(t.error_intent),
                iso(t.started_at) or "",
                iso(t.ended_at) or "",
                exact_text(t.duration_s),
                str(t.n_samples),
                _opt(s.max_pulse_width_us),
                _opt(s.max_current_ma),
                _opt(uc(s.total_charge_nc)),
                str(s.stimulated_samples),
                str(t.n_events),
                "" if t.dose is None else _opt(t.dose.total_charge_uc),
                "" if rating is None else _opt(rating.rating),
                "" if rating is None else text_cell(rating.note or ""),
                *_effort_cells(t.effort),
                _opt(t.missing_samples),
                _opt(t.missing_gap_ms),
                text_cell(t.missing_note),
                *_fitted_cells(t.fitted, r.period_s),
            )
        )
    return _csv(TRIAL_HEADER, rows)


def _fitted_cells(f: FittedModel | None, period_s: float) -> tuple[str, ...]:
    """The fitted model the controller used (clinical mode); blank in paper mode, without a
    fit, and for sessions stored before fesapp recorded it (migration 0008)."""
    if f is None:
        return ("",) * 7
    return (
        exact_text(f.zeta),
        exact_text(f.omega),
        exact_text(f.k),
        _opt(f.k_se),
        exact_text(seconds(f.T, period_s)),
        str(f.T),
        _opt(f.delay_ms),
    )


def joints_csv(r: SessionReport) -> str:
    """One row per trial and joint (multi-joint sessions), angles in degrees."""
    rows = []
    for t in r.trials:
        for j in t.joints:
            c, e = j.selected, j.effort
            rows.append(
                (
                    str(r.session_id),
                    text_cell(r.patient_code),
                    str(t.index),
                    text_cell(t.status),
                    str(j.info.index),
                    text_cell(j.info.joint),
                    _opt(j.info.channel),
                    text_cell(j.info.muscle or ""),
                    text_cell(j.info.sensor or ""),
                    _opt(j.rms_error_reference_deg),
                    _opt(j.rms_error_intent_deg),
                    _opt(j.error_reference),
                    _opt(j.error_intent),
                    "" if c is None else str(c.index),
                    "" if c is None else exact_text(c.zeta),
                    "" if c is None else exact_text(c.omega),
                    "" if c is None else exact_text(c.k),
                    "" if c is None else exact_text(seconds(c.T, r.period_s)),
                    "" if c is None else str(c.T),
                    _opt(e.k_shown),
                    _opt(e.k_se),
                    _flag(e.k_uncertain),
                    _opt(e.k_measured_trial),
                    _opt(e.stim_effect),
                    _opt(j.max_of("pulse_width_us")),
                    _opt(j.max_of("current_ma")),
                    *_fitted_cells(j.fitted, r.period_s),
                )
            )
    return _csv(JOINT_HEADER, rows)


def record_csv(r: SessionReport) -> str:
    """The dose and the therapist's record, one (item, value, unit) row each."""
    items: list[tuple[str, object, str]] = []
    d = r.dose
    if d is not None:
        items += [
            ("stimulated_repetitions", d.stimulated_repetitions, "trials"),
            ("stimulated_time", d.stimulated_time_s, "s"),
            ("max_pulse_width", d.max_pulse_width_us, "us"),
            ("max_current", d.max_current_ma, "mA"),
            ("stimulation_frequency", d.frequency_hz, "Hz"),
            ("total_delivered_charge", d.total_charge_uc, "uC"),
        ]
        items += [(f"channel[{c.channel}].delivered_charge", c.charge_uc, "uC") for c in d.channels]
    rec = r.record
    items.append(("comfort_limit", rec.comfort_limit, "0-10"))
    if rec.chart is not None:
        items += [(f"chart.{name}", getattr(rec.chart, name), "") for name in RECORD_FIELDS]
    for x in rec.decisions:
        items.append((f"comfort_decision.trial[{x.trial_index}]", x.decision, ""))
    rows = [
        (
            str(r.session_id),
            text_cell(r.patient_code),
            item,
            text_cell(value) if isinstance(value, str) else _opt(value),
            unit,
        )
        for item, value, unit in items
    ]
    return _csv(RECORD_HEADER, rows)


def _signal_columns(r: SessionReport) -> list[tuple[str, int | None]]:
    """(signal, column or None for a 1-D signal), known signals first, in a fixed order."""
    names = [n for n in SIGNAL_NAMES if any(n in t.signals for t in r.trials)]
    names += sorted({n for t in r.trials for n in t.signals} - set(SIGNAL_NAMES))
    columns: list[tuple[str, int | None]] = []
    for name in names:
        arrays = [t.signals[name] for t in r.trials if name in t.signals]
        if all(a.ndim == 1 for a in arrays):
            columns.append((name, None))
        else:
            width = max(int(np.prod(a.shape[1:])) for a in arrays)
            columns.extend((name, j) for j in range(width))
    return columns


def signals_csv(r: SessionReport) -> str:
    columns = _signal_columns(r)
    names = {n: SIGNAL_COLUMNS.get(n, (n, False))[0] for n, _ in columns}
    # multi-joint: a joint's column is named by its joint (one column per joint)
    widths = {n: sum(1 for m, _ in columns if m == n) for n, _ in columns}
    joint_names = [j.joint for j in r.joints]

    def column(n: str, j: int | None) -> str:
        if j is None:
            return names[n]
        if joint_names and widths[n] == len(joint_names):
            return f"{names[n]}[{joint_names[j]}]"
        return f"{names[n]}[{j}]"

    header = ["trial_index", "sample"] + [column(n, j) for n, j in columns]
    rows = []
    for t in r.trials:
        flat = {
            n: by_sample(deg_array(a) if SIGNAL_COLUMNS.get(n, ("", False))[1] else a)
            for n, a in t.signals.items()
        }
        for i in range(t.n_samples):
            row = [str(t.index), str(i)]
            for name, j in columns:
                a = flat.get(name)
                col = 0 if j is None else j
                row.append("" if a is None or col >= a.shape[1] else exact_text(a[i, col]))
            rows.append(row)
    return _csv(header, rows)


def events_csv(r: SessionReport) -> str:
    rows = (
        (
            str(r.session_id),
            text_cell(r.patient_code),
            str(e.id),
            iso(e.at) or "",
            "" if e.trial_index is None else str(e.trial_index),
            _opt(e.trial_time_s),
            text_cell(e.kind),
            text_cell(event_sentence(e.kind, e.detail)),
            text_cell(json.dumps(dict(e.detail), sort_keys=True, ensure_ascii=False)),
        )
        for e in r.events
    )
    return _csv(EVENT_HEADER, rows)


def steps(report: SessionReport) -> int:
    return 5 if report.joints else 4


def write(report: SessionReport, out_dir: Path, tracker: Steps) -> list[Path]:
    paths = []
    for suffix, make in (
        ("trials", trials_csv),
        ("signals", signals_csv),
        ("events", events_csv),
        ("record", record_csv),
        *((("joints", joints_csv),) if report.joints else ()),
    ):
        path = write_text(out_dir / f"session-{report.session_id}-{suffix}.csv", make(report))
        tracker.advance(path.name)
        paths.append(path)
    return paths
