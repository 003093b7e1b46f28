"""Archiving patients: hidden from lists, everything kept; only an admin sees and restores them.
There is no delete: a clinic's charts are kept."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from fesapp.store import Actor, Store, StoreError
from fesapp.tui.data import when
from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.widgets.topbar import TopBar


def archive(store: Store, actor: Actor, patient_id: int) -> str:
    with store.unit_of_work(actor) as repo:
        return repo.archive_patient(patient_id).code


def restore(store: Store, actor: Actor, patient_id: int) -> str:
    with store.unit_of_work(actor) as repo:
        return repo.restore_patient(patient_id).code


def archived_rows(store: Store, actor: Actor) -> list[tuple[int, str, str]]:
    """(id, code, archived at) of archived patients (admins only: PermissionDenied)."""
    with store.unit_of_work(actor) as repo:
        return [(p.id, p.code, when(p.archived_at)) for p in repo.archived_patients()]


def ask_archive(screen: Screen, patient_id: int, code: str, done) -> None:
    """Confirm, archive, then `done()`; a refusal is shown, nothing else changes."""

    def answer(yes: bool | None) -> None:
        if not yes:
            return
        try:
            archive(screen.app.store, screen.app.actor, patient_id)
        except StoreError as exc:
            screen.notify(str(exc), severity="error")
            return
        screen.notify(f"Patient {code} archived (kept; an admin can restore it).")
        done()

    screen.app.push_screen(
        ConfirmScreen(
            f"Archive patient {code}?\n\nThe patient disappears from the lists; every record "
            "is kept and an administrator can restore it. Nothing is deleted.",
            "Archive (Y)",
        ),
        answer,
    )


class ArchivedPatientsScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("r", "restore", "Restore"),
        Binding("ctrl+b", "back", "Back"),
    ]

    def compose(self) -> ComposeResult:
        yield TopBar("Archived patients")
        with Vertical(classes="page"):
            yield Static("[b]Archived patients[/b] (R restores the selected one)")
            yield DataTable(id="archived", cursor_type="row", zebra_stripes=True)
            yield Static("", id="archived-message", classes="error")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#archived", DataTable).add_columns("Code", "Archived (UTC)")
        self.reload()

    def reload(self) -> None:
        table = self.query_one("#archived", DataTable)
        table.clear()
        try:
            rows = archived_rows(self.app.store, self.app.actor)
        except StoreError as exc:
            self.query_one("#archived-message", Static).update(str(exc))
            return
        for pid, code, at in rows:
            table.add_row(code, at, key=str(pid))
        table.focus()

    def action_restore(self) -> None:
        table = self.query_one("#archived", DataTable)
        if not table.row_count:
            return
        key = table.coordinate_to_cell_key(table.cursor_coordinate).row_key.value
        try:
            code = restore(self.app.store, self.app.actor, int(key))
        except StoreError as exc:
            self.query_one("#archived-message", Static).update(str(exc))
            return
        self.notify(f"Patient {code} restored.")
        self.reload()

    def action_back(self) -> None:
        self.app.pop_screen()
