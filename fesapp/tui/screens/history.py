"""History: a patient's past sessions, each with its trials and error chart; export from here.

Errors are the RMS error per trial in degrees; the only k is the patient's own effort (the
controller's model shows as its movement duration, `fesapp.tui.widgets.trial_table`); the chart
has an axis, the trial numbers, and aborted trials in their place (✗).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from fesapp.effort_wording import (
    K_LABEL,
    assistance_note,
    joints_k_sentence,
    k_cell,
    k_sentence,
    percent,
)
from fesapp.tui import data
from fesapp.tui.charts import bar_chart
from fesapp.tui.widgets.live_plots import JOINT_COLOURS, joint_legend, joint_series
from fesapp.tui.widgets.plot import COLOURS, LinePlot
from fesapp.tui.widgets.topbar import TopBar
from fesapp.tui.widgets.trial_table import (
    add_joint_trial_columns,
    add_trial_columns,
    add_trial_row,
    movement_cell,
)
from fesapp.units import deg, deg_array, rms_deg, seconds
from fesapp.wording import abort_reason_sentence


def trial_cells(t: data.TrialRow, period_s: float) -> tuple[str, ...]:
    """The history's trial row (columns: `fesapp.tui.widgets.trial_table.TRIAL_COLUMNS`)."""

    def rms(norm: float | None) -> str:
        value = rms_deg(norm, t.samples)
        return "" if value is None else f"{value:.1f}"

    T = None if t.selected is None else t.selected[3]
    note = abort_reason_sentence(t.abort_reason) or ("voluntary only" if t.index == 0 else "")
    check = assistance_note(t.check_trial, t.assistance)
    note = f"{check}; {note}" if check and note else check or note
    missed = t.missing_note
    note = f"{note}; {missed}" if missed and note else missed or note
    return (
        str(t.index),
        t.status,
        f"{seconds(t.samples, period_s):.1f}",
        rms(t.error_reference),
        rms(t.error_intent),
        k_cell(t.k_shown, t.k_se, t.k_uncertain),
        movement_cell(T, period_s, t.switched),
        note,
    )


def joint_trial_cells(t: data.TrialRow, period_s: float) -> tuple[str, ...]:
    """A stored multi-joint trial's row: per joint its RMS error against the intended movement
    [°] and its k (columns: `trial_table.add_joint_trial_columns`)."""
    note = abort_reason_sentence(t.abort_reason) or ("voluntary only" if t.index == 0 else "")
    missed = t.missing_note
    note = f"{note}; {missed}" if missed and note else missed or note
    cells = []
    for j in t.joints:
        value = rms_deg(j.error_intent, t.samples)
        rms = "" if value is None else f"{value:.1f}"
        k = "" if j.k_shown is None else f"k {k_cell(j.k_shown, j.k_se, j.k_uncertain)}"
        cells.append(" ".join(x for x in (rms, k) if x))
    return (str(t.index), t.status, f"{seconds(t.samples, period_s):.1f}", *cells, note)


def session_k_sentence(trials: list[data.TrialRow]) -> str:
    """The patient's own effort k at the end of the session (its last trial that has one; a
    multi-joint session's: each joint's, 'Patient's own effort k after trial 4: shoulder
    0.40 ± <0.01 · elbow 0.22 ± 0.01')."""
    for t in reversed(trials):
        if t.k_shown is not None:
            text = k_sentence(t.k_shown, t.k_se, t.k_uncertain, t.k_measured_trial)
            return text + _stim_effect_change(trials)
    joints = joints_k_sentence(
        (t.index, [(j.joint, j.k_shown, j.k_se, j.k_uncertain) for j in t.joints]) for t in trials
    )
    if not joints:
        return ""
    return f"{K_LABEL} {joints}" if joints.startswith("after") else f"{K_LABEL}: {joints}"


def _stim_effect_change(trials: list[data.TrialRow]) -> str:
    """'; stimulation effect 103 % (trial 1) -> 96 % (trial 40)': how much the muscle moved
    per unit of the calibrated stimulation, first and last measured (FES fatigue lowers it)."""
    measured = [t for t in trials if t.stim_effect is not None]
    if not measured:
        return ""
    first, last = measured[0], measured[-1]
    text = f"; stimulation effect {percent(first.stim_effect)} (trial {first.index})"
    if last is not first:
        text += f" -> {percent(last.stim_effect)} (trial {last.index})"
    return text


ERRORS_LABEL = "RMS error against the reference per trial [°] (✗ = aborted)"
JOINT_ERRORS_LABEL = (
    "RMS error against the reference per trial [°], of the joint with the largest (✗ = aborted)"
)


def trial_error_deg(t: data.TrialRow) -> float | None:
    """A trial's RMS error against the reference [°]; a multi-joint trial's: its worst joint's
    (its own norm runs over every joint's samples)."""
    if not t.joints:
        return rms_deg(t.error_reference, t.samples)
    values = [v for j in t.joints if (v := rms_deg(j.error_reference, t.samples)) is not None]
    return max(values, default=None)


def error_chart(trials: list[data.TrialRow], width: int) -> str:
    """The RMS error vs the reference per trial (`trial_error_deg`), aborted trials marked in
    place."""
    if not trials:
        return ""
    values = [trial_error_deg(t) for t in trials]
    lines = bar_chart(
        values,
        [str(t.index) for t in trials],
        [t.status == "aborted" for t in trials],
        height=5,
        width=width,
        unit="trial",
    )
    return "\n".join(lines)


def first_channel(samples: np.ndarray) -> np.ndarray:
    """Samples of the first stimulation channel ((N,) or (N, channels) arrays)."""
    return samples if samples.ndim == 1 else samples[:, 0]


class HistoryScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("x", "export", "Export session"),
        Binding("p", "chart('start')", "Electrodes"),
        Binding("n", "chart('end')", "Notes"),
        Binding("ctrl+b", "back", "Back"),
    ]

    def __init__(
        self, patient_id: int, session_id: int | None = None, *, offer_export: bool = False
    ) -> None:
        super().__init__()
        self.patient_id, self.session_id, self.offer_export = patient_id, session_id, offer_export
        self.figures: data.SessionFigures | None = None
        self.joints: tuple[str, ...] = ()  # the shown session's joints (multi-joint only)

    def compose(self) -> ComposeResult:
        yield TopBar("Session history")
        with Vertical(classes="page"):
            yield Static("", id="history-title", classes="heading")
            yield DataTable(id="sessions", cursor_type="row", zebra_stripes=True)
            yield Static("", id="trials-title")
            yield Static(ERRORS_LABEL, id="chart-label")
            yield Static("", id="errors", markup=False)
            yield DataTable(id="trials", cursor_type="row", zebra_stripes=True)
            with Horizontal(id="history-plots"):
                yield LinePlot("Angle", ("reference", "angle"), (0.0, 1.0), unit="°", id="h-angle")
                yield LinePlot(
                    "Stimulation",
                    ("pulse width",),
                    (0.0, 1.0),
                    unit="us",
                    colours=("orange1",),
                    id="h-pulse",
                )
        yield Footer()

    def on_mount(self) -> None:
        code, _ = data.current_limits(self.app.store, self.app.actor, self.patient_id)
        self.query_one("#history-title", Static).update(f"Sessions of patient [b]{code}[/b]")
        sessions = self.query_one("#sessions", DataTable)
        sessions.add_columns("Session", "Started (UTC)", "Ended", "Status", "Trials", "Therapist")
        add_trial_columns(self.query_one("#trials", DataTable))
        rows = data.session_rows(self.app.store, self.app.actor, self.patient_id)
        for s in rows:
            sessions.add_row(
                str(s.id), s.started, s.ended, s.status, str(s.trials), s.therapist, key=str(s.id)
            )
        if rows:
            if self.session_id is None:
                self.session_id = rows[0].id
            sessions.move_cursor(row=sessions.get_row_index(str(self.session_id)))
            self.show_session(self.session_id)
        else:
            self.query_one("#trials-title", Static).update("No sessions yet.")
        sessions.focus()
        if self.offer_export:
            self.notify("Session ended. Press X to export it.")

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key.value is None:
            return
        if event.data_table.id == "sessions":
            self.show_session(int(event.row_key.value))
        elif event.data_table.id == "trials":
            self.show_trial(int(event.row_key.value))

    def show_trial(self, index: int) -> None:
        """Plot one stored trial: the angle against its reference, and the pulse width; of a
        multi-joint trial every joint's angle (its reference in grey) and every channel's
        pulse width."""
        figures = self.figures
        if figures is None or index not in figures.signals:
            return
        n = figures.samples_per_trial  # an aborted trial shows where it stopped
        angle = self.query_one("#h-angle", LinePlot)
        pulse = self.query_one("#h-pulse", LinePlot)
        lo, hi = figures.angle_range
        angle.y_range = (round(deg(lo)), round(deg(hi)))
        pulse.y_range = (0.0, figures.pulse_max_us)
        signals = figures.signals[index]
        if self.joints:
            angle.title = f"Trial {index}: joint angles"
            angles, pulses = joint_series(
                signals["reference"], signals["angle"], signals["pulse_width_us"], len(self.joints)
            )
            angle.set_data(angles, n)
            pulse.set_data(pulses, n)
            return
        sig = {name: first_channel(a) for name, a in signals.items()}
        angle.title = f"Trial {index}: angle"
        angle.set_data([deg_array(sig["reference"]), deg_array(sig["angle"])], n)
        pulse.set_data([sig["pulse_width_us"]], n)

    def _legends(self, joints: tuple[str, ...]) -> None:
        """The trial plots' legends: one angle and one pulse width, or one per joint."""
        self.joints = joints
        angle = self.query_one("#h-angle", LinePlot)
        pulse = self.query_one("#h-pulse", LinePlot)
        if joints:
            angle.labels = ("reference", *joints)
            angle.colours, angle.series_colours = joint_legend(joints)
            pulse.labels = joints
            pulse.colours = pulse.series_colours = JOINT_COLOURS[: len(joints)]
        else:
            angle.labels, angle.colours = ("reference", "angle"), COLOURS
            angle.series_colours = COLOURS
            pulse.labels, pulse.colours = ("pulse width",), ("orange1",)
            pulse.series_colours = pulse.colours

    def show_session(self, session_id: int) -> None:
        if self.figures is not None and session_id == self.session_id:
            return  # already shown (the cursor event repeats the mount's call)
        self.session_id = session_id
        trials = data.session_trials(self.app.store, self.app.actor, session_id)
        self.figures = data.session_figures(self.app.store, self.app.actor, session_id)
        k = session_k_sentence(trials)
        self.query_one("#trials-title", Static).update(
            f"[b]Session {session_id}[/b]: {len(trials)} trials" + (f" · {k}" if k else "")
        )
        width = max(self.size.width - 4, 40)
        self.query_one("#errors", Static).update(error_chart(trials, width))
        table = self.query_one("#trials", DataTable)
        joints = next((tuple(j.joint for j in t.joints) for t in trials if t.joints), ())
        label = JOINT_ERRORS_LABEL if joints else ERRORS_LABEL
        self._legends(joints)
        self.query_one("#chart-label", Static).update(label)
        table.clear(columns=True)  # a multi-joint session has a column per joint
        if joints:
            add_joint_trial_columns(table, joints)
        else:
            add_trial_columns(table)
        for t in trials:
            cells = (
                joint_trial_cells(t, self.figures.period_s)
                if t.joints
                else trial_cells(t, self.figures.period_s)
            )
            add_trial_row(table, cells, key=str(t.index))
        if trials:
            table.move_cursor(row=len(trials) - 1)  # the last trial's figure
            self.show_trial(trials[-1].index)

    def action_export(self) -> None:
        from fesapp.tui.screens.export import ExportScreen

        if self.session_id is None:
            self.notify("No session to export.", severity="warning")
            return
        self.app.push_screen(ExportScreen(self.session_id))

    def action_chart(self, part: str) -> None:
        """The selected session's chart (electrodes and skin before, or skin after and notes),
        e.g. when the form was put off at the session's start or end."""
        from fesapp.tui.screens.chart import SessionChartScreen

        if self.session_id is not None:
            self.app.push_screen(SessionChartScreen(self.session_id, part))

    def action_back(self) -> None:
        self.app.pop_screen()
