"""The report's tables as plain text rows, shared by the HTML and PDF writers."""

from __future__ import annotations

import json
from dataclasses import dataclass

from fesapp.report.model import CandidateInfo, SessionReport, StimulationTotals
from fesapp.report.render import number, when


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    wide: bool = False  # many columns: writers use a smaller font


TRIAL_COLUMNS = (
    "trial", "status", "abort reason", "model", "zeta", "omega", "k", "T", "switched",
    "error vs ref", "error vs intent", "duration [s]", "samples", "max PW [us]",
    "max I [mA]", "charge [nC]", "events",
)  # fmt: skip


def model_text(c: CandidateInfo | None) -> str:
    if c is None:
        return "none"
    return f"#{c.index}: zeta {c.zeta:g}, omega {c.omega:g}, k {c.k:g}, T {c.T}"


def _stim_text(s: StimulationTotals) -> str:
    if s.total_charge_nc is None:
        return "not recorded"
    return (
        f"max pulse width {number(s.max_pulse_width_us)} us, max current "
        f"{number(s.max_current_ma)} mA, total charge {number(s.total_charge_nc)} nC, "
        f"{s.stimulated_samples} stimulated samples"
    )


def session_table(r: SessionReport) -> Table:
    rows = [
        ("session", str(r.session_id)),
        ("patient (pseudonym)", r.patient_code),
        ("therapist", r.therapist),
        ("started", when(r.started_at)),
        ("ended", when(r.ended_at)),
        ("status", r.status + (f": {r.end_reason}" if r.end_reason else "")),
        ("limits version", f"{r.limits.version} (set {when(r.limits.created_at)})"),
    ]
    return Table("Session", ("item", "value"), tuple(rows))


def summary_table(r: SessionReport) -> Table:
    s = r.summary
    aborted = "; ".join(f"trial {i}: {why}" for i, why in s.aborted) or "none"
    events = ", ".join(f"{kind} {count}" for kind, count in s.events_by_kind) or "none"
    final = "-" if s.final_trial is None else f"trial {s.final_trial}"
    rows = [
        ("trials", f"{s.n_trials} ({s.n_complete} complete, {s.n_aborted} aborted)"),
        ("aborted trials", aborted),
        ("final errors", f"{final}: vs reference {number(s.final_error_reference)} rad, "
                         f"vs intention {number(s.final_error_intent)} rad"),
        ("selected model", model_text(s.selected)),
        ("model switches", str(s.n_switches)),
        ("stimulation totals", _stim_text(s.stimulation)),
        ("safety events", events),
    ]  # fmt: skip
    return Table("Summary", ("item", "value"), tuple(rows))


def config_table(r: SessionReport) -> Table:
    return Table("Configuration", ("item", "value"), r.config_summary)


def limits_table(r: SessionReport) -> Table:
    lim = r.limits
    rows = [
        ("max frequency", f"{number(lim.max_frequency_hz)} Hz"),
        ("max pulse-width step", f"{number(lim.max_pulse_width_step_us)} us per sample"),
        ("angle window", f"{number(lim.angle_min_rad)} .. {number(lim.angle_max_rad)} rad"),
        ("max trial / session", f"{number(lim.max_trial_s)} s / {number(lim.max_session_s)} s"),
    ]
    rows += [
        (f"channel {c.channel}", f"max {number(c.max_current_ma)} mA, "
                                 f"max {number(c.max_pulse_width_us)} us")
        for c in lim.channels
    ]  # fmt: skip
    return Table(f"Safety limits (version {lim.version})", ("limit", "value"), tuple(rows))


def trials_table(r: SessionReport) -> Table:
    rows = []
    for t in r.trials:
        c, s = t.selected, t.stimulation
        rows.append(
            (
                str(t.index) + (" (voluntary)" if t.voluntary else ""),
                t.status,
                t.abort_reason or "",
                "-" if c is None else str(c.index),
                "-" if c is None else number(c.zeta),
                "-" if c is None else number(c.omega),
                "-" if c is None else number(c.k),
                "-" if c is None else str(c.T),
                "yes" if t.switched else "no",
                number(t.error_reference),
                number(t.error_intent),
                number(t.duration_s),
                str(t.n_samples),
                number(s.max_pulse_width_us),
                number(s.max_current_ma),
                number(s.total_charge_nc),
                str(t.n_events),
            )
        )
    return Table("Trials", TRIAL_COLUMNS, tuple(rows), wide=True)


def events_table(r: SessionReport) -> Table:
    rows = tuple(
        (
            when(e.at),
            "-" if e.trial_index is None else str(e.trial_index),
            number(e.trial_time_s),
            e.kind,
            json.dumps(dict(e.detail), sort_keys=True, ensure_ascii=False),
        )
        for e in r.events
    )
    return Table("Safety events", ("time", "trial", "t in trial [s]", "kind", "detail"), rows)


def all_tables(r: SessionReport) -> list[Table]:
    return [
        session_table(r),
        summary_table(r),
        config_table(r),
        limits_table(r),
        trials_table(r),
        events_table(r),
    ]
