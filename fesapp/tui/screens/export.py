"""Export one session (HTML, PDF, CSV, JSON) from stored data, in a worker with progress."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import ClassVar

from rich.markup import escape
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Checkbox, Input, ProgressBar, Static

from fesapp.tui.errors import export_failure

FORMATS = ("html", "pdf", "csv", "json")
REPORTS_MISSING = "Reports are not available in this installation (fesapp.report is missing)."


def default_export_dir() -> str:
    from platformdirs import user_documents_dir

    return str(Path(user_documents_dir()) / "fesapp-exports")


def reports_available() -> bool:
    try:
        import fesapp.report  # noqa: F401
    except ImportError:
        return False
    return True


class ExportScreen(ModalScreen[list[Path] | None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+s", "export", "Export"),
        Binding("ctrl+b", "close", "Close"),
        Binding("escape", "close", "Close", show=False),
    ]

    def __init__(self, session_id: int) -> None:
        super().__init__()
        self.session_id = session_id
        self.written: list[Path] = []

    def compose(self) -> ComposeResult:
        with Vertical(id="export-box", classes="dialog"):
            yield Static(f"[b]Export session {self.session_id}[/b] (pseudonym code only)")
            with Horizontal(id="export-formats"):
                for fmt in FORMATS:
                    yield Checkbox(fmt.upper(), value=fmt != "pdf", id=f"fmt-{fmt}")
            yield Static("Folder", classes="label")
            yield Input(self.app.export_dir or default_export_dir(), id="export-dir")
            yield ProgressBar(id="export-progress", show_eta=False)
            yield Static("", id="export-message")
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
        formats = [f for f in FORMATS if self.query_one(f"#fmt-{f}", Checkbox).value]
        folder = self.query_one("#export-dir", Input).value.strip()
        message = self.query_one("#export-message", Static)
        if not formats:
            message.update("Choose at least one format.")
            return
        if not folder:
            message.update("Give the folder to write to.")
            return
        if not reports_available():
            message.update(REPORTS_MISSING)
            return
        self.query_one("#export", Button).disabled = True
        message.update("Exporting…")
        self.export(formats, Path(folder).expanduser())

    @work(thread=True, exclusive=True, exit_on_error=False, group="export")
    def export(self, formats: list[str], folder: Path) -> None:
        from fesapp.report import export_session

        app = self.app
        bar = self.query_one("#export-progress", ProgressBar)
        accepts_progress = "progress" in inspect.signature(export_session).parameters
        written: list[Path] = []
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for n, fmt in enumerate(formats):

                def progress(done: int, total: int, what: str = "", n: int = n) -> None:
                    step = (n + done / max(total, 1)) / len(formats) * 100
                    app.call_from_thread(bar.update, total=100, progress=step)

                kwargs = {"progress": progress} if accepts_progress else {}
                written += export_session(
                    app.store, app.actor, self.session_id, fmt, folder, **kwargs
                )
        except Exception as exc:
            app.call_from_thread(self.finished, written, export_failure(exc, folder))
            return
        app.call_from_thread(self.finished, written, None)

    def finished(self, written: list[Path], error: str | None) -> None:
        self.written += written
        self.query_one("#export", Button).disabled = False
        self.query_one("#export-progress", ProgressBar).update(total=100, progress=100)
        lines = [f"Wrote {p}" for p in written]
        if error:
            lines.append(f"[b red]{escape(error)}[/]")
        self.query_one("#export-message", Static).update("\n".join(lines) or "Nothing written.")
