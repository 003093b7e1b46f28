"""History: a patient's past sessions, each with its trials and error curve; export from here."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Sparkline, Static

from fesapp.tui import data
from fesapp.tui.widgets.plot import LinePlot
from fesapp.tui.widgets.topbar import TopBar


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

    def compose(self) -> ComposeResult:
        yield TopBar("Session history")
        with Vertical(classes="page"):
            yield Static("", id="history-title", classes="heading")
            yield DataTable(id="sessions", cursor_type="row", zebra_stripes=True)
            yield Static("", id="trials-title")
            yield Static("Error against the reference per trial:", id="sparkline-label")
            yield Sparkline([], id="errors")
            yield DataTable(id="trials", cursor_type="row", zebra_stripes=True)
            with Horizontal(id="history-plots"):
                yield LinePlot(
                    "Angle", ("reference", "angle"), (0.0, 1.0), unit="rad", id="h-angle"
                )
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
        self.query_one("#trials", DataTable).add_columns(
            "Trial", "Status", "Samples", "‖e‖ ref", "‖e‖ intent", "Switch", "Model #", "Note"
        )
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
        """Plot one stored trial: the angle against its reference, and the pulse width."""
        figures = self.figures
        if figures is None or index not in figures.signals:
            return
        sig = {name: first_channel(a) for name, a in figures.signals[index].items()}
        n = figures.samples_per_trial  # an aborted trial shows where it stopped
        angle = self.query_one("#h-angle", LinePlot)
        angle.title, angle.y_range = f"Trial {index}: angle", figures.angle_range
        angle.set_data([sig["reference"], sig["angle"]], n)
        pulse = self.query_one("#h-pulse", LinePlot)
        pulse.y_range = (0.0, figures.pulse_max_us)
        pulse.set_data([sig["pulse_width_us"]], n)

    def show_session(self, session_id: int) -> None:
        if self.figures is not None and session_id == self.session_id:
            return  # already shown (the cursor event repeats the mount's call)
        self.session_id = session_id
        trials = data.session_trials(self.app.store, self.app.actor, session_id)
        self.figures = data.session_figures(self.app.store, self.app.actor, session_id)
        self.query_one("#trials-title", Static).update(
            f"[b]Session {session_id}[/b]: {len(trials)} trials"
        )
        errors = [t.error_reference for t in trials if t.error_reference is not None]
        self.query_one("#errors", Sparkline).data = errors
        table = self.query_one("#trials", DataTable)
        table.clear()
        for t in trials:
            cells = (
                str(t.index),
                t.status,
                str(t.samples),
                "" if t.error_reference is None else f"{t.error_reference:.3f}",
                "" if t.error_intent is None else f"{t.error_intent:.3f}",
                "yes" if t.switched else "",
                "" if t.selected_candidate is None else str(t.selected_candidate),
                t.abort_reason or ("voluntary only" if t.index == 0 else ""),
            )
            table.add_row(*cells, key=str(t.index))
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
