"""The report's tables as plain text rows, shared by the HTML and PDF writers.

What a clinician reads: angles in degrees, errors as RMS degrees, durations in seconds, charge
in uC, events and aborts as sentences; every column header names its unit. The only k of the
trials table is the patient's own effort; the controller's model shows there as its movement
duration and whether it switched. The model's full parameters (the bank candidate's zeta,
omega, k, T) are in a technical table of their own, labelled as the controller's model. In
clinical mode with the fit (migration 0008) that model is the fitted one: the summary's "fitted
model", the trials table's "fitted model's movement duration" and the technical table of the
fitted model with its bank candidate.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from fesapp.report.dose import Dose
from fesapp.report.joints import JointInfo, joint_summaries, worst_joint
from fesapp.report.model import (
    CandidateInfo,
    FittedModel,
    SessionReport,
    StimulationTotals,
    TrialReport,
)
from fesapp.report.render import number, when
from fesapp.units import deg, seconds
from fesapp.wording import abort_reason_sentence, event_sentence


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    wide: bool = False  # many columns: writers use a smaller font
    note: str = ""  # a sentence the writers print with the table


TRIAL_COLUMNS = (
    "trial", "status", "why it stopped", "movement duration [s]", "new model",
    "patient's own effort k", "assistance [% of the learned input]",
    "stimulation effect [% of the calibrated map]",
    "RMS error vs reference [°]", "RMS error vs intended [°]", "duration [s]",
    "max pulse width [us]", "max current [mA]", "delivered charge [uC]", "comfort [0-10 NRS]",
    "events",
)  # fmt: skip


DURATION = "movement duration [s]"
FITTED_DURATION = "fitted model's movement duration [s]"

CONTROLLER_TITLE = "Controller's model per trial (for engineers)"
CONTROLLER_NOTE = (
    "The bank candidate the controller selected after each trial. Its k is a grid value of the "
    "controller's model, not the patient's own effort (that is in the trials table)."
)
CONTROLLER_COLUMNS = (
    "trial", "bank candidate", "zeta", "omega [rad/s]", "model k (not the patient's)", "T [s]",
    "switched",
)  # fmt: skip


FITTED_TITLE = "Controller's fitted model per trial (for engineers)"
FITTED_NOTE = (
    "The model the clinical fit found after each trial, which the controller of the next trial "
    "is built on; the bank candidate is the grid model nearest it. The patient's own effort k "
    "as the therapist reads it is in the trials table."
)
FITTED_COLUMNS = (
    "trial", "zeta", "omega [rad/s]", "fitted k", "k standard error", "T [s]",
    "input delay [ms]", "bank candidate", "switched",
)  # fmt: skip


def model_text(c: CandidateInfo | FittedModel | None, period_s: float = 0.01) -> str:
    """The summary's line: the movement duration the controller's last model asks for (and a
    fitted model's identified input delay)."""
    if c is None:
        return "none"
    text = f"movement duration {number(seconds(c.T, period_s))} s"
    if isinstance(c, FittedModel) and c.delay_ms is not None:
        text += f", input delay {number(c.delay_ms)} ms"
    return text


def _stim_text(s: StimulationTotals) -> str:
    if s.total_charge_nc is None:
        return "not recorded"
    return (
        f"max pulse width {number(s.max_pulse_width_us)} us, max current "
        f"{number(s.max_current_ma)} mA, {s.stimulated_samples} stimulated samples "
        "(delivered charge: see the stimulation dose)"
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
    errors = (f"{final}: vs reference {_deg_text(s.final_rms_reference_deg)}, "
              f"vs intended movement {_deg_text(s.final_rms_intent_deg)}")  # fmt: skip
    model = ("fitted model" if s.fitted else "selected model", model_text(s.selected, r.period_s))
    if r.joints:
        errors, model = _joint_summary_rows(r)
    rows = [
        ("trials", f"{s.n_trials} ({s.n_complete} complete, {s.n_aborted} aborted)"),
        ("aborted trials", aborted),
        ("final RMS errors", errors),
        model,
        ("new models (switches)", str(s.n_switches)),
        ("patient's own effort k", r.effort_sentence),
        ("stimulation totals", _stim_text(s.stimulation)),
        ("safety events", events),
    ]  # fmt: skip
    return Table("Summary", ("item", "value"), tuple(rows))


def _joint_summary_rows(r: SessionReport) -> tuple[str, tuple[str, str]]:
    """A multi-joint session's final RMS errors and models, per joint: 'trial 4: vs reference
    shoulder 0.3° · elbow 0.3° · wrist 0.1°; vs intended movement ...', and ('fitted model',
    'shoulder: movement duration 3.01 s, input delay 40 ms · elbow: ...')."""
    joints = joint_summaries(r)
    final = "-" if not joints or joints[0].final_trial is None else f"trial {joints[0].final_trial}"

    def errors(attr: str) -> str:
        return " · ".join(f"{j.info.joint} {_deg_text(getattr(j, attr))}" for j in joints)

    text = (f"{final}: vs reference {errors('final_rms_reference_deg')}; "
            f"vs intended movement {errors('final_rms_intent_deg')}")  # fmt: skip
    fitted = any(isinstance(j.model, FittedModel) for j in joints)
    models = " · ".join(f"{j.info.joint}: {model_text(j.model, r.period_s)}" for j in joints)
    return text, ("fitted model" if fitted else "selected model", models)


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
    rows += [(f"channel {c.channel}", _channel_limit_text(c)) for c in lim.channels]
    return Table(f"Safety limits (version {lim.version})", ("limit", "value"), tuple(rows))


def _channel_limit_text(c) -> str:
    """A channel's limits, the joint its muscle moves, and that joint's own angle window
    (none: the version's window above applies)."""
    text = f"max {number(c.max_current_ma)} mA, max {number(c.max_pulse_width_us)} us"
    joint = getattr(c, "joint", None)
    if c.angle_min_rad is not None and c.angle_max_rad is not None:
        whose = f"{joint} " if joint else ""
        text += f", {whose}angle window {deg(c.angle_min_rad):.0f}° .. {deg(c.angle_max_rad):.0f}°"
    elif joint:
        text += f", {joint}"
    return text


def trials_table(r: SessionReport) -> Table:
    rows = []
    for t in r.trials:
        c, s = t.model, t.stimulation  # clinical mode: the fitted model where stored
        movement = "-" if c is None else number(seconds(c.T, r.period_s))
        k, effect = t.effort.cell, t.effort.stim_effect_cell
        ref, intent = _deg_cell(t.rms_error_reference_deg), _deg_cell(t.rms_error_intent_deg)
        if t.joints:  # each joint has its own: the worst error, the rest in the joint tables
            movement = _per_joint(j.model is not None for j in t.joints)
            k = _per_joint(j.effort.k_shown is not None for j in t.joints)
            effect = _per_joint(j.effort.stim_effect is not None for j in t.joints)
            ref, intent = (_worst_cell(t, f"rms_error_{e}_deg") for e in ("reference", "intent"))
        rows.append(
            (
                str(t.index) + (" (voluntary)" if t.voluntary else ""),
                t.status,
                abort_reason_sentence(t.abort_reason),
                movement,
                "yes" if t.switched else "no",
                k,
                t.effort.assistance_cell,
                effect,
                ref,
                intent,
                number(t.duration_s),
                number(s.max_pulse_width_us),
                number(s.max_current_ma),
                _charge(t.dose),
                _rating(r, t.index),
                str(t.n_events),
            )
        )
    columns = TRIAL_COLUMNS
    if r.fitted:
        columns = tuple(FITTED_DURATION if h == DURATION else h for h in columns)
    note = missing_samples_note(r)
    if r.joints:
        note = f"{JOINTS_TRIALS_NOTE} {note}".strip()
    return Table("Trials", columns, tuple(rows), wide=True, note=note)


JOINTS_TRIALS_NOTE = (  # one line of the PDF page
    "A multi-joint trial's RMS errors here are those of its joint with the largest error "
    "(named); each joint's own values are in its table below."
)
PER_JOINT = "per joint, below"


def _per_joint(known: Iterable[bool]) -> str:
    """A multi-joint trial's cell of a value each joint has: where to read it ('-' when no joint
    has one, as in a single-joint trial)."""
    return PER_JOINT if any(known) else "-"


def _worst_cell(t: TrialReport, attr: str) -> str:
    """A multi-joint trial's RMS error cell: its worst joint's, named ('2.4 (elbow)'), or '-'."""
    worst = worst_joint(t, attr)
    return "-" if worst is None else f"{worst[0]:.1f} ({worst[1]})"


def missing_samples_note(r: SessionReport) -> str:
    """Which trials missed control deadlines and what learning did with them ('' if none):
    'Trial 3: 12 samples missed (a 120 ms stall); not used for learning.'"""
    return " ".join(f"Trial {t.index}: {t.missing_note}." for t in r.trials if t.missing_note)


def controller_table(r: SessionReport) -> Table:
    """The technical table: the controller's selected bank candidate after each trial (in
    clinical mode with the fit: the fitted model, `fitted_table`; a multi-joint session: each
    joint's, `joints_model_table`)."""
    if r.joints:
        return joints_model_table(r)
    if r.fitted:
        return fitted_table(r)
    rows = tuple(
        (
            str(t.index),
            "-" if c is None else str(c.index),
            "-" if c is None else number(c.zeta),
            "-" if c is None else number(c.omega),
            "-" if c is None else number(c.k),
            "-" if c is None else number(seconds(c.T, r.period_s)),
            "yes" if t.switched else "no",
        )
        for t in r.trials
        for c in (t.selected,)
    )
    return Table(CONTROLLER_TITLE, CONTROLLER_COLUMNS, rows, note=CONTROLLER_NOTE)


def fitted_table(r: SessionReport) -> Table:
    """Clinical mode: the fitted model after each trial, with its bank candidate."""
    rows = tuple(
        (
            str(t.index),
            *_model_cells(t.fitted, t.fitted, r.period_s),
            "-" if t.selected is None else str(t.selected.index),
            "yes" if t.switched else "no",
        )
        for t in r.trials
    )
    return Table(FITTED_TITLE, FITTED_COLUMNS, rows, note=FITTED_NOTE)


def _model_cells(
    m: FittedModel | CandidateInfo | None, f: FittedModel | None, period_s: float
) -> tuple[str, ...]:
    """A model's zeta, omega, k, then the fit's k standard error, the model's T [s], then the
    fit's input delay [ms] ('-' where not known)."""
    return (
        "-" if m is None else number(m.zeta),
        "-" if m is None else number(m.omega),
        "-" if m is None else number(m.k),
        "-" if f is None or f.k_se is None else number(f.k_se),
        "-" if m is None else number(seconds(m.T, period_s)),
        "-" if f is None or f.delay_ms is None else number(f.delay_ms),
    )


JOINTS_MODEL_TITLE = "Controller's model per trial and joint (for engineers)"
JOINTS_MODEL_NOTE = (  # one line of the PDF page
    "Each joint's controller after each trial: its fitted model, or without a fit its bank "
    "candidate. Its k is the model's, not the patient's own effort (in each joint's table)."
)
JOINTS_MODEL_COLUMNS = (
    "trial", "joint", "model", "zeta", "omega [rad/s]", "model k (not the patient's)",
    "k standard error", "T [s]", "input delay [ms]", "bank candidate",
)  # fmt: skip


def joints_model_table(r: SessionReport) -> Table:
    """A multi-joint session's technical table: per trial and joint its controller's model."""
    rows = []
    for t in r.trials:
        for j in t.joints:
            m, f = j.model, j.fitted
            kind = "-" if m is None else "bank candidate" if f is None else "fitted model"
            rows.append(
                (
                    str(t.index),
                    j.info.joint,
                    kind,
                    *_model_cells(m, f, r.period_s),
                    "-" if j.selected is None else str(j.selected.index),
                )
            )
    return Table(JOINTS_MODEL_TITLE, JOINTS_MODEL_COLUMNS, tuple(rows), note=JOINTS_MODEL_NOTE)


def _charge(dose: Dose | None) -> str:
    value = None if dose is None else dose.total_charge_uc
    return "not known" if value is None else number(value)


def _rating(r: SessionReport, index: int) -> str:
    rating = r.record.rating_of(index)
    if rating is None:
        return "-"
    text = "skipped" if rating.rating is None else str(rating.rating)
    return text + (" (limit)" if index in r.record.warnings else "")


def dose_table(r: SessionReport) -> Table:
    """The session's stimulation dose (`fesapp.report.dose`), per channel where it differs."""
    d = r.dose
    if d is None:
        return Table("Stimulation dose", ("item", "value"), (("dose", "not recorded"),))
    total = d.total_charge_uc
    stimulated = [t for t in r.trials if t.dose is not None and t.dose.stimulated_repetitions]
    rows = [
        ("stimulated trials", f"{d.stimulated_repetitions}"
         + (f" ({', '.join(str(t.index) for t in stimulated)})" if stimulated else "")),
        ("total stimulation time", f"{number(d.stimulated_time_s)} s"),
        ("highest pulse width used", "-" if d.max_pulse_width_us is None
         else f"{number(d.max_pulse_width_us)} us"),
        ("highest current used", "-" if d.max_current_ma is None
         else f"{number(d.max_current_ma)} mA"),
        ("total delivered charge", "not known (no stimulation frequency stored)" if total is None
         else f"{number(total)} uC"),
    ]  # fmt: skip
    if len(d.channels) > 1:
        rows += [
            (f"channel {c.channel}", f"charge {'-' if c.charge_uc is None else number(c.charge_uc)}"
             f" uC, max {number(c.max_pulse_width_us)} us, max {number(c.max_current_ma)} mA")
            for c in d.channels
        ]  # fmt: skip
    return Table("Stimulation dose", ("item", "value"), tuple(rows))


def record_table(r: SessionReport) -> Table:
    """The therapist's record: comfort ratings and notes, decisions, the session chart."""
    rec = r.record
    rows: list[tuple[str, str]] = []
    limit = "-" if rec.comfort_limit is None else str(rec.comfort_limit)
    rated = [x.rating for x in rec.ratings if x.rating is not None]
    summary = "none" if not rated else (
        f"{len(rated)} rated, highest {max(rated)}, mean {sum(rated) / len(rated):.1f}"
    )  # fmt: skip
    rows.append(("comfort ratings (0-10)", f"{summary}; comfort limit {limit}"))
    for x in rec.ratings:
        value = "skipped" if x.rating is None else str(x.rating)
        rows.append((f"trial {x.trial_index}", value + (f": {x.note}" if x.note else "")))
    for d in rec.decisions:
        who = f" ({d.by})" if d.by else ""
        rows.append((f"comfort limit, trial {d.trial_index}", f"{d.decision}{who}"))
    c = rec.chart
    if c is None:
        rows.append(("session chart", "no electrode placement or notes recorded"))
    else:
        where = ", ".join(v for v in (c.muscle, c.side) if v) or "-"
        channel = "" if c.channel is None else f" (channel {c.channel})"
        rows += [
            ("electrodes", f"{where}{channel}; size {c.electrode_size or '-'}"),
            ("positions", c.positions or "-"),
            ("skin before", (c.skin_before or "not checked")
             + (f" - {c.skin_before_note}" if c.skin_before_note else "")),
            ("skin after", (c.skin_after or "not checked")
             + (f" - {c.skin_after_note}" if c.skin_after_note else "")),
            ("therapist's notes", c.notes or "-"),
        ]  # fmt: skip
    return Table("Clinical record", ("item", "value"), tuple(rows))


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


JOINT_COLUMNS = (
    "trial", "status", "RMS error vs reference [°]", "RMS error vs intended [°]",
    "patient's own effort k", "stimulation effect [% of the calibrated map]",
    "movement duration [s]", "max pulse width [us]",
)  # fmt: skip


def joint_note(r: SessionReport, joint: JointInfo) -> str:
    """The sentence above a joint's table, for the therapist."""
    sensor = f" measured by the {joint.sensor}" if joint.sensor else ""
    return (
        f"The {joint.joint} angle{sensor}: after each trial, how far it stayed from its "
        "reference (RMS error in degrees over this joint's samples) and the patient's own "
        f"effort k that the {joint.joint}'s controller found. Aborted trials have no error."
    )


def joint_table(r: SessionReport, joint: JointInfo) -> Table:
    """One joint of a multi-joint session: its error and the patient's k per trial."""
    rows = []
    for t in r.trials:
        j = next((x for x in t.joints if x.info.index == joint.index), None)
        if j is None:
            continue
        c = j.model
        rows.append(
            (
                str(t.index) + (" (voluntary)" if t.voluntary else ""),
                t.status,
                _deg_cell(j.rms_error_reference_deg),
                _deg_cell(j.rms_error_intent_deg),
                j.effort.cell,
                j.effort.stim_effect_cell,
                "-" if c is None else number(seconds(c.T, r.period_s)),
                number(j.max_of("pulse_width_us")),
            )
        )
    return Table(joint.title, JOINT_COLUMNS, tuple(rows), note=joint_note(r, joint))


def joint_tables(r: SessionReport) -> list[Table]:
    """The per-joint tables of a multi-joint session; [] for a single-joint one."""
    return [joint_table(r, j) for j in r.joints]


def _deg_cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def all_tables(r: SessionReport) -> list[Table]:
    return [
        session_table(r),
        summary_table(r),
        dose_table(r),
        record_table(r),
        config_table(r),
        limits_table(r),
        trials_table(r),
        events_table(r),
        controller_table(r),
    ]
