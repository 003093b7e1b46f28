"""Patients: the list (search by pseudonym code) and creating a patient."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen, Screen
from textual.widgets import Button, DataTable, Footer, Input, Static

from fesapp.store import StoreError
from fesapp.store.patients import validate_patient_code
from fesapp.tui import data
from fesapp.tui.widgets.topbar import TopBar


class NewPatientScreen(ModalScreen[int | None]):
    """Ask for the pseudonym code (no names here: codes only)."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+b", "cancel", "Cancel"),
        Binding("escape", "cancel", "Cancel", show=False),
    ]

    def compose(self) -> ComposeResult:
        with Vertical(id="new-patient-box", classes="dialog"):
            yield Static("[b]New patient[/b]\nPseudonym code only, e.g. P-017 (never a name).")
            yield Input(id="code", placeholder="code")
            yield Static("", id="new-patient-message", classes="error")
            with Horizontal(classes="buttons"):
                yield Button("Create", id="create", variant="primary")
                yield Button("Cancel", id="cancel")

    def on_mount(self) -> None:
        self.query_one("#code", Input).focus()

    def on_input_submitted(self) -> None:
        self.create()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "create":
            self.create()
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)

    def create(self) -> None:
        code = self.query_one("#code", Input).value
        try:
            validate_patient_code(code)
            patient_id = data.create_patient(self.app.store, self.app.actor, code)
        except (StoreError, ValueError) as exc:
            self.query_one("#new-patient-message", Static).update(str(exc))
            return
        self.dismiss(patient_id)


class PatientsScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+n", "new_patient", "New patient"),
        Binding("ctrl+f", "search", "Search"),
        Binding("ctrl+l", "logout", "Log out"),
        Binding("ctrl+r", "archived", "Archived (admin)"),
    ]

    def compose(self) -> ComposeResult:
        yield TopBar("Patients")
        with Vertical(classes="page"):
            yield Input(id="search", placeholder="search by code (Ctrl+F)")
            yield DataTable(id="patients", cursor_type="row", zebra_stripes=True)
            yield Static("Enter: open the patient · Ctrl+N: new patient", classes="hint")
        yield Footer()

    def on_mount(self) -> None:
        table = self.query_one("#patients", DataTable)
        table.add_columns("Code", "Created (UTC)", "Limits", "Sessions")
        self.reload()
        table.focus()

    def on_screen_resume(self) -> None:
        self.reload()

    def reload(self, select: int | None = None) -> None:
        table = self.query_one("#patients", DataTable)
        table.clear()
        rows = data.patient_rows(self.app.store, self.app.actor, self.query_one("#search").value)
        for row in rows:
            limits = "none" if row.limits_version is None else f"v{row.limits_version}"
            table.add_row(row.code, row.created, limits, str(row.sessions), key=str(row.id))
        if select is not None:
            table.move_cursor(row=table.get_row_index(str(select)))

    def on_input_changed(self, event: Input.Changed) -> None:
        self.reload()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.query_one("#patients", DataTable).focus()

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        from fesapp.tui.screens.patient import PatientScreen

        self.app.push_screen(PatientScreen(int(event.row_key.value)))

    def action_archived(self) -> None:
        from fesapp.tui.screens.archive import ArchivedPatientsScreen

        if not (self.app.actor and self.app.actor.is_admin):
            self.notify("Only an administrator sees and restores archived patients.")
            return
        self.app.push_screen(ArchivedPatientsScreen())

    def action_logout(self) -> None:
        self.app.log_out()

    def action_search(self) -> None:
        self.query_one("#search", Input).focus()

    def action_new_patient(self) -> None:
        def created(patient_id: int | None) -> None:
            if patient_id is not None:
                self.reload(select=patient_id)
                self.notify("Patient created.")

        self.app.push_screen(NewPatientScreen(), created)
