"""The report's tables as plain text rows, shared by the HTML and PDF writers.

What a clinician reads: angles in degrees, errors as RMS degrees, durations in seconds, the
model as zeta/omega/k/T (T in seconds), charge in uC, events and aborts as sentences; every
column header names its unit.
"""

from __future__ import annotations

from dataclasses import dataclass

from fesapp.report.model import CandidateInfo, SessionReport, StimulationTotals
from fesapp.report.render import number, when
from fesapp.units import deg, fmt_uc, seconds, uc
from fesapp.wording import abort_reason_sentence, event_sentence


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    wide: bool = False  # many columns: writers use a smaller font


TRIAL_COLUMNS = (
    "trial", "status", "why it stopped", "zeta", "omega [rad/s]", "k", "T [s]", "switched",
    "RMS error vs reference [°]", "RMS error vs intended [°]", "duration [s]",
    "max pulse width [us]", "max current [mA]", "charge [uC]", "events",
)  # fmt: skip


def model_text(c: CandidateInfo | None, period_s: float = 0.01) -> str:
    if c is None:
        return "none"
    return (
        f"zeta {c.zeta:g}, omega {c.omega:g} rad/s, k {c.k:g}, T {number(seconds(c.T, period_s))} s"
    )


def _stim_text(s: StimulationTotals) -> str:
    if s.total_charge_nc is None:
        return "not recorded"
    return (
        f"max pulse width {number(s.max_pulse_width_us)} us, max current "
        f"{number(s.max_current_ma)} mA, total charge {fmt_uc(s.total_charge_nc)}, "
        f"{s.stimulated_samples} stimulated samples"
    )


def _deg_text(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}°"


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
    aborted = (
        "; ".join(f"trial {i}: {abort_reason_sentence(why)}" for i, why in s.aborted) or "none"
    )
    events = ", ".join(f"{kind} {count}" for kind, count in s.events_by_kind) or "none"
    final = "-" if s.final_trial is None else f"trial {s.final_trial}"
    rows = [
        ("trials", f"{s.n_trials} ({s.n_complete} complete, {s.n_aborted} aborted)"),
        ("aborted trials", aborted),
        ("final RMS errors", f"{final}: vs reference {_deg_text(s.final_rms_reference_deg)}, "
                             f"vs intended movement {_deg_text(s.final_rms_intent_deg)}"),
        ("selected model", model_text(s.selected, r.period_s)),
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
        ("angle window", f"{deg(lim.angle_min_rad):.0f}° .. {deg(lim.angle_max_rad):.0f}°"),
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
                abort_reason_sentence(t.abort_reason),
                "-" if c is None else number(c.zeta),
                "-" if c is None else number(c.omega),
                "-" if c is None else number(c.k),
                "-" if c is None else number(seconds(c.T, r.period_s)),
                "yes" if t.switched else "no",
                "-" if t.rms_error_reference_deg is None else f"{t.rms_error_reference_deg:.1f}",
                "-" if t.rms_error_intent_deg is None else f"{t.rms_error_intent_deg:.1f}",
                number(t.duration_s),
                number(s.max_pulse_width_us),
                number(s.max_current_ma),
                number(uc(s.total_charge_nc)),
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
            event_sentence(e.kind, e.detail),
        )
        for e in r.events
    )
    header = ("time (UTC)", "trial", "time in trial [s]", "kind", "what happened")
    return Table("Safety events", header, rows)


def all_tables(r: SessionReport) -> list[Table]:
    return [
        session_table(r),
        summary_table(r),
        config_table(r),
        limits_table(r),
        trials_table(r),
        events_table(r),
    ]
