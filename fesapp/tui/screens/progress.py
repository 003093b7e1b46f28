"""Progress: one patient across sessions (errors in degrees, k, T, dose, comfort, notes), and
the export of the progress report (audited, like every export)."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
from rich.markup import escape
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import ModalScreen, Screen
from textual.widgets import Button, Checkbox, DataTable, Footer, Input, Static

from fesapp.report import ExportError
from fesapp.report.patient_export import PATIENT_FORMATS, export_patient, load_progress
from fesapp.report.progress import PatientProgress
from fesapp.report.progress_doc import HEADER, chart_lines, rows
from fesapp.store import StoreError
from fesapp.tui.errors import export_failure
from fesapp.tui.widgets.plot import LinePlot
from fesapp.tui.widgets.topbar import TopBar

# The report's columns (progress_doc.HEADER), short enough for a 120-column terminal.
COLUMNS = ("Session", "Date", "Status", "Trials", "Vol. err °", "Final err °", "k", "T s",
           "Stim s", "Reps", "Charge µC", "Max µs", "Max mA", "Comfort max/mean")  # fmt: skip
assert len(COLUMNS) == len(HEADER)


def _series(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _top(*series: np.ndarray) -> float:
    finite = [float(np.nanmax(s)) for s in series if np.isfinite(s).any()]
    return max(finite, default=1.0) * 1.1 or 1.0


class ProgressScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("x", "export", "Export progress report"),
        Binding("ctrl+b", "back", "Back"),
    ]

    def __init__(self, code: str) -> None:
        super().__init__()
        self.code = code
        self.progress: PatientProgress | None = None

    def compose(self) -> ComposeResult:
        yield TopBar("Progress")
        with VerticalScroll(classes="page"):
            yield Static(f"Progress of patient [b]{self.code}[/b]", classes="heading")
            yield DataTable(id="progress", cursor_type="row", zebra_stripes=True)
            with Horizontal(id="progress-plots"):
                yield LinePlot(
                    "RMS error", ("voluntary only", "final"), (0.0, 1.0), unit="deg",
                    colours=("orange1", "bright_green"), id="p-error",
                )  # fmt: skip
                yield LinePlot(
                    "Comfort", ("max", "limit"), (0.0, 10.0), colours=("dodger_blue1", "red"),
                    id="p-comfort",
                )  # fmt: skip
            yield Static("", id="progress-notes")
        yield Footer()

    def on_mount(self) -> None:
        table = self.query_one("#progress", DataTable)
        table.add_columns(*COLUMNS)
        try:
            _, self.progress = load_progress(self.app.store, self.app.actor, self.code)
        except (ExportError, StoreError) as exc:
            self.query_one("#progress-notes", Static).update(f"[b red]{escape(str(exc))}[/]")
            return
        p = self.progress
        for row in rows(p):
            table.add_row(*row, key=row[0])
        n = len(p.sessions)
        vol = _series([s.voluntary_error_deg for s in p.sessions])
        fin = _series([s.final_error_deg for s in p.sessions])
        error = self.query_one("#p-error", LinePlot)
        error.y_range = (0.0, _top(vol, fin))
        error.set_data([vol, fin], n)
        comfort = _series([s.comfort_max for s in p.sessions])
        self.query_one("#p-comfort", LinePlot).set_data(
            [comfort, np.full(n, float(p.comfort_limit))], n
        )
        notes = []
        for s in p.sessions:
            notes.append(f"[b]Session {s.session_id}, {s.date}[/b]")
            notes += [f"  {label}: {escape(text)}" for label, text in chart_lines(s)]
        self.query_one("#progress-notes", Static).update("\n".join(notes) or "No sessions yet.")

    def action_export(self) -> None:
        self.app.push_screen(ProgressExportScreen(self.code))

    def action_back(self) -> None:
        self.app.pop_screen()


class ProgressExportScreen(ModalScreen[list[Path] | None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+s", "export", "Export"),
        Binding("ctrl+b", "close", "Close"),
    ]

    def __init__(self, code: str) -> None:
        super().__init__()
        self.code = code
        self.written: list[Path] = []

    def compose(self) -> ComposeResult:
        from fesapp.tui.screens.export import default_export_dir

        with Vertical(id="progress-export-box", classes="dialog"):
            yield Static(f"[b]Progress report of {self.code}[/b] (pseudonym code only; audited)")
            with Horizontal(id="progress-export-formats"):
                for fmt in PATIENT_FORMATS:
                    yield Checkbox(fmt.upper(), value=fmt != "pdf", id=f"pfmt-{fmt}")
            yield Static("Folder", classes="label")
            yield Input(self.app.export_dir or default_export_dir(), id="progress-export-dir")
            yield Static("", id="progress-export-message")
            with Horizontal(classes="buttons"):
                yield Button("Export (Ctrl+S)", id="export", variant="primary")
                yield Button("Close (Ctrl+B)", id="close")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "export":
            self.action_export()
        else:
            self.action_close()

    def action_close(self) -> None:
        self.dismiss(self.written or None)

    def action_export(self) -> None:
        formats = [f for f in PATIENT_FORMATS if self.query_one(f"#pfmt-{f}", Checkbox).value]
        folder = self.query_one("#progress-export-dir", Input).value.strip()
        message = self.query_one("#progress-export-message", Static)
        if not formats or not folder:
            message.update("Choose at least one format and the folder to write to.")
            return
        self.query_one("#export", Button).disabled = True
        message.update("Exporting…")
        self.export(formats, Path(folder).expanduser())

    @work(thread=True, exclusive=True, exit_on_error=False, group="export")
    def export(self, formats: list[str], folder: Path) -> None:
        app, written = self.app, []
        try:
            for fmt in formats:
                written += export_patient(app.store, app.actor, self.code, fmt, folder)
        except Exception as exc:
            app.call_from_thread(self.finished, written, export_failure(exc, folder))
            return
        app.call_from_thread(self.finished, written, None)

    def finished(self, written: list[Path], error: str | None) -> None:
        self.written += written
        self.query_one("#export", Button).disabled = False
        lines = [f"Wrote {p}" for p in written] + ([f"[b red]{escape(error)}[/]"] if error else [])
        self.query_one("#progress-export-message", Static).update("\n".join(lines))
