"""One patient: current safety limits, their version history, and the session history."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from fesapp.tui import data
from fesapp.tui.screens.limits import limits_problems_text
from fesapp.tui.widgets.topbar import TopBar


class PatientScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s", "new_session", "New session"),
        Binding("l", "limits", "Limits"),
        Binding("h", "history", "History"),
        Binding("g", "progress", "Progress"),
        Binding("a", "archive", "Archive"),
        Binding("k", "comfort", "Comfort limit"),
        Binding("ctrl+b", "back", "Back"),
    ]

    def __init__(self, patient_id: int) -> None:
        super().__init__()
        self.patient_id = patient_id
        self.overview: data.PatientOverview | None = None

    def compose(self) -> ComposeResult:
        yield TopBar("Patient")
        with Vertical(classes="page"):
            yield Static("", id="patient-code", classes="heading")
            yield Static("", id="limits-problems", classes="warning")
            with Horizontal(id="patient-panels"):
                with Vertical(classes="panel", id="limits-panel"):
                    yield Static("[b]Current safety limits[/b]", id="limits-title")
                    yield DataTable(id="limits", show_header=False, cursor_type="none")
                with Vertical(classes="panel"):
                    yield Static("[b]Limits versions[/b]")
                    yield DataTable(id="limits-history", cursor_type="none")
            yield Static("[b]Sessions[/b]")
            yield DataTable(id="sessions", cursor_type="row", zebra_stripes=True)
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#limits", DataTable).add_columns("what", "value")
        self.query_one("#limits-history", DataTable).add_columns("Version", "Created", "By")
        self.query_one("#sessions", DataTable).add_columns(
            "Session", "Started (UTC)", "Status", "Trials", "Therapist"
        )
        self.reload()

    def on_screen_resume(self) -> None:
        self.reload()

    def reload(self) -> None:
        ov = data.patient_overview(self.app.store, self.app.actor, self.patient_id)
        self.overview = ov
        self.query_one("#patient-code", Static).update(f"Patient [b]{ov.code}[/b]")
        version = "none" if ov.limits_version is None else f"version {ov.limits_version}"
        self.query_one("#limits-title", Static).update(f"[b]Current safety limits[/b] ({version})")
        problems = self.query_one("#limits-problems", Static)
        problems.display = bool(ov.limit_problems)
        problems.update(limits_problems_text(ov.limit_problems))
        limits = self.query_one("#limits", DataTable)
        limits.clear()
        for label, value in data.limits_lines(ov.limits):
            limits.add_row(label, value)
        history = self.query_one("#limits-history", DataTable)
        history.clear()
        for v in ov.history:
            history.add_row(f"v{v.version}", v.created, v.by)
        sessions = self.query_one("#sessions", DataTable)
        sessions.clear()
        for s in ov.sessions:
            sessions.add_row(
                str(s.id), s.started, s.status, str(s.trials), s.therapist, key=str(s.id)
            )

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        if event.data_table.id == "sessions":
            from fesapp.tui.screens.history import HistoryScreen

            self.app.push_screen(HistoryScreen(self.patient_id, int(event.row_key.value)))

    def action_new_session(self) -> None:
        from fesapp.tui.screens.new_session import NewSessionScreen

        if self.overview is not None and self.overview.limits is None:
            self.notify(
                "This patient has no safety limits: an admin must set them first.",
                severity="error",
            )
            return
        if self.overview is not None and self.overview.limit_problems:
            self.notify(
                data.session_refusal(self.overview.limit_problems), severity="error", timeout=20
            )
            return
        self.app.push_screen(NewSessionScreen(self.patient_id))

    def action_limits(self) -> None:
        from fesapp.tui.screens.limits import LimitsScreen

        self.app.push_screen(LimitsScreen(self.patient_id))

    def action_history(self) -> None:
        from fesapp.tui.screens.history import HistoryScreen

        self.app.push_screen(HistoryScreen(self.patient_id))

    def action_progress(self) -> None:
        from fesapp.tui.screens.progress import ProgressScreen

        if self.overview is not None:
            self.app.push_screen(ProgressScreen(self.overview.code))

    def action_comfort(self) -> None:
        from fesapp.tui.screens.rating import ComfortLimitScreen

        self.app.push_screen(ComfortLimitScreen(self.patient_id))

    def action_archive(self) -> None:
        from fesapp.tui.screens.archive import ask_archive

        if self.overview is not None:
            ask_archive(self, self.patient_id, self.overview.code, self.app.pop_screen)

    def action_back(self) -> None:
        self.app.pop_screen()
