"""The comfort rating after each stimulated trial: one key press on the 0-10 scale, skippable.

The bar appears in the live screen when a stimulated trial has ended and takes the focus:
0-9 rate (+ is 10), N adds a short note first (Enter keeps it), S skips. T (the next trial) and
E (end) still reach the live screen, so a therapist who does not rate simply goes on: nothing is
stored for a skipped trial unless a note was typed. A rating at or above the patient's comfort
limit asks whether to continue; the answer is stored as an event, and "no" ends the session.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, Static

from fesapp.store import Actor, Store, StoreError
from fesapp.store.records import RatingOutcome

# A note may be typed between trials only: the app lets Space type in inputs of this class
# while nothing stimulates (Escape stays the e-stop).
BETWEEN_TRIALS = "between-trials"


def store_rating(
    store: Store, actor: Actor, session_id: int, trial: int, rating: int | None, note: str | None
) -> RatingOutcome:
    with store.unit_of_work(actor) as repo:
        return repo.rate_trial(session_id, trial, rating, note)


def store_decision(store: Store, actor: Actor, session_id: int, trial: int, go_on: bool) -> None:
    with store.unit_of_work(actor) as repo:
        repo.record_comfort_decision(session_id, trial, go_on)


class RatingBar(Vertical, can_focus=True):
    """Asks for the comfort rating of one trial; `on_limit(outcome)` is called at the limit."""

    BINDINGS: ClassVar[list[BindingType]] = [
        *(Binding(str(n), f"rate({n})", show=False) for n in range(10)),
        Binding("plus", "rate(10)", show=False),
        Binding("n", "note", "Note", show=False),
        Binding("s", "skip", "Skip rating", show=False),
    ]

    def __init__(self, on_limit: Callable[[int, RatingOutcome], None], **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.on_limit = on_limit
        self.session_id: int | None = None
        self.trial: int | None = None
        self.rating: int | None = None
        self.display = False

    def compose(self) -> ComposeResult:
        yield Static("", id="rating-question")
        yield Input(
            placeholder="short note, Enter to keep it", id="rating-note", classes=BETWEEN_TRIALS
        )

    def on_mount(self) -> None:
        self.query_one("#rating-note", Input).display = False

    @property
    def waiting(self) -> bool:
        return self.display and self.trial is not None and self.rating is None

    def ask(self, session_id: int, trial: int) -> None:
        self.session_id, self.trial, self.rating = session_id, trial, None
        note = self.query_one("#rating-note", Input)
        note.value, note.display = "", False
        self._say(
            f"[b]Trial {trial} done. Comfort 0-10?[/b] (0 = no discomfort, 10 = worst)  "
            "Press [b]0[/b]-[b]9[/b], [b]+[/b] for 10 · [b]N[/b] note · [b]S[/b] skip · "
            "T next trial"
        )
        self.display = True
        self.focus()

    def _say(self, text: str) -> None:
        self.query_one("#rating-question", Static).update(text)

    def _note(self) -> str | None:
        return self.query_one("#rating-note", Input).value.strip() or None

    def action_rate(self, value: int) -> None:
        if self.trial is None or self.session_id is None:
            return
        try:
            outcome = store_rating(
                self.app.store, self.app.actor, self.session_id, self.trial, value, self._note()
            )
        except StoreError as exc:
            self._say(f"[b red]Rating not stored: {exc}[/]")
            return
        self.rating = value
        self.query_one("#rating-note", Input).display = False
        limit = f" (limit {outcome.comfort_limit})"
        self._say(f"Trial {self.trial}: comfort {value}{limit} recorded.")
        if outcome.at_limit:
            self.on_limit(self.trial, outcome)

    def action_note(self) -> None:
        if self.trial is None:
            return
        note = self.query_one("#rating-note", Input)
        note.display = True
        note.focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        if self.rating is not None and self.session_id is not None and self.trial is not None:
            store_rating(
                self.app.store, self.app.actor, self.session_id, self.trial, self.rating,
                self._note(),
            )  # fmt: skip
            self._say(f"Trial {self.trial}: comfort {self.rating} and note recorded.")
        else:
            self._say(f"Note kept. Trial {self.trial}: press 0-9 or + to rate, S to skip.")
        self.focus()

    def action_skip(self) -> None:
        self.skip()

    def skip(self) -> None:
        """No rating for this trial; a typed note is still stored."""
        if self.trial is None or self.session_id is None:
            return
        note = self._note()
        if self.rating is None and note:
            store_rating(self.app.store, self.app.actor, self.session_id, self.trial, None, note)
        self.trial = None
        self.display = False


def comfort_limit(store: Store, actor: Actor, patient_id: int) -> int:
    with store.unit_of_work(actor) as repo:
        return repo.get_patient(patient_id).comfort_limit


def save_comfort_limit(store: Store, actor: Actor, patient_id: int, text: str) -> int:
    """Parse and store the limit (a whole number 0-10); InvalidData/FormError name the problem."""
    from fesapp.tui.forms import FormError

    try:
        value = int(text.strip())
    except ValueError:
        raise FormError("comfort_limit", f"{text.strip() or 'nothing'!r} is not 0-10") from None
    with store.unit_of_work(actor) as repo:
        return repo.set_comfort_limit(patient_id, value).comfort_limit


class ComfortLimitScreen(ModalScreen[int | None]):
    """The patient's comfort limit: a rating at or above it asks whether to continue."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+s", "save", "Save"),
        Binding("ctrl+b", "cancel", "Cancel"),
    ]

    def __init__(self, patient_id: int) -> None:
        super().__init__()
        self.patient_id = patient_id

    def compose(self) -> ComposeResult:
        current = comfort_limit(self.app.store, self.app.actor, self.patient_id)
        with Vertical(id="comfort-box", classes="dialog"):
            yield Static(
                "[b]Comfort limit[/b] (0-10). A rating at or above it after a trial asks "
                "whether to continue the session. Ctrl+S saves."
            )
            yield Input(str(current), id="comfort-limit")
            yield Static("", id="comfort-message", classes="error")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.action_save()

    def action_save(self) -> None:
        from fesapp.tui.forms import FormError

        text = self.query_one("#comfort-limit", Input).value
        try:
            value = save_comfort_limit(self.app.store, self.app.actor, self.patient_id, text)
        except (FormError, StoreError) as exc:
            self.query_one("#comfort-message", Static).update(str(exc))
            return
        self.app.notify(f"Comfort limit {value} saved.")
        self.dismiss(value)

    def action_cancel(self) -> None:
        self.dismiss(None)
