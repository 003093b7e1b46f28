"""The session chart: a short form at session start (electrodes, skin before) and at the end
(skin after, the therapist's notes). Every saved field is audited by the store.

`chart_values(fields)` turns the form's text into store fields (no Textual), so the parsing is
tested without a terminal; the store checks sides, skin states and lengths once more.
"""

from __future__ import annotations

from typing import Any, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Select, Static

from fesapp.store import Actor, Store, StoreError
from fesapp.store.models import SIDES, SKIN_STATES
from fesapp.tui.forms import FormError
from fesapp.tui.screens.rating import BETWEEN_TRIALS

ELECTRODE_SIZES = ("4x4 cm", "5x5 cm", "5x9 cm", "round 3.2 cm", "round 5 cm")
POSITIONS = (
    "motor point of the lateral head",
    "motor point of the long head",
    "proximal: 3 cm below the posterior deltoid; distal: 3 cm above the olecranon",
)
START_FIELDS = ("channel", "muscle", "side", "electrode_size", "positions", "skin_before",
                "skin_before_note")  # fmt: skip
END_FIELDS = ("skin_after", "skin_after_note", "notes")
DEFAULT_MUSCLE = "triceps brachii"


def chart_values(fields: dict[str, str | None]) -> dict[str, Any]:
    """Form text -> store fields: empty text = not recorded; channel a whole number 1-8."""
    out: dict[str, Any] = {}
    for name, text in fields.items():
        value = (text or "").strip() or None
        if name == "channel" and value is not None:
            try:
                number = int(value)
            except ValueError:
                raise FormError(name, f"channel: {value!r} is not a whole number") from None
            if not 1 <= number <= 8:
                raise FormError(name, f"channel must be 1-8, got {number}")
            out[name] = number
        else:
            out[name] = value
    return out


def load_chart(store: Store, actor: Actor, session_id: int) -> dict[str, Any]:
    with store.unit_of_work(actor) as repo:
        row = repo.get_session_record(session_id)
        session = repo.get_session(session_id)
        channel = ((session.config or {}).get("stimulation") or {}).get("channel")
        if row is None:
            return {"channel": channel, "muscle": DEFAULT_MUSCLE}
        return {f: getattr(row, f) for f in START_FIELDS + END_FIELDS}


def dose_text(store: Store, actor: Actor, session_id: int) -> str:
    """The session's dose in one sentence, computed from its stored trials."""
    from fesapp.report.dose import session_dose

    with store.unit_of_work(actor) as repo:
        session = repo.load_session(session_id)
        signals = [{s.name: s.array() for s in t.signals} for t in session.trials]
        dose = session_dose(dict(session.config or {}), signals)
    charge = (
        ", ".join(
            f"channel {c.channel} {c.charge_uc:.0f} uC"
            if c.charge_uc is not None
            else f"channel {c.channel} charge not known"
            for c in dose.channels
        )
        or "no stimulation"
    )
    top = (
        f"; highest {dose.max_pulse_width_us:g} us at {dose.max_current_ma:g} mA"
        if dose.max_pulse_width_us is not None and dose.max_current_ma is not None
        else ""
    )
    return (
        f"Dose: {dose.stimulated_time_s:.1f} s of stimulation in "
        f"{dose.stimulated_repetitions} repetitions; {charge}{top}."
    )


def save_chart(store: Store, actor: Actor, session_id: int, values: dict[str, Any]) -> None:
    with store.unit_of_work(actor) as repo:
        repo.save_session_record(session_id, **values)


def _text(value: object) -> str:
    return "" if value is None else str(value)


class SessionChartScreen(ModalScreen[bool]):
    """`part` 'start' (electrodes, skin before) or 'end' (skin after, notes); True if saved."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+s", "save", "Save"),
        Binding("ctrl+b", "later", "Later"),
    ]

    def __init__(self, session_id: int, part: str = "start") -> None:
        super().__init__()
        if part not in ("start", "end"):
            raise ValueError(f"part must be 'start' or 'end', got {part!r}")
        self.session_id, self.part = session_id, part

    @property
    def fields(self) -> tuple[str, ...]:
        return START_FIELDS if self.part == "start" else END_FIELDS

    def compose(self) -> ComposeResult:
        v = load_chart(self.app.store, self.app.actor, self.session_id)
        title = (
            "Electrodes and skin check before stimulation"
            if self.part == "start"
            else "Skin check after stimulation and session notes"
        )
        with VerticalScroll(id="chart-box", classes="dialog"):
            yield Static(f"[b]Session {self.session_id}: {title}[/b]  (Ctrl+S save, Ctrl+B later)")
            if self.part == "start":
                yield from self._row("Channel", Input(_text(v["channel"]), id="chart-channel"))
                yield from self._row("Muscle", Input(_text(v["muscle"]), id="chart-muscle"))
                yield from self._row("Side", self._select("side", SIDES, v.get("side")))
                yield from self._row(
                    "Electrode size",
                    self._select("electrode_size", ELECTRODE_SIZES, v.get("electrode_size")),
                )
                yield from self._row(
                    "Positions",
                    Input(
                        _text(v.get("positions")),
                        id="chart-positions",
                        placeholder="free text, or pick below",
                    ),
                )
                yield from self._row("", self._select("position_pick", POSITIONS, None))
                skin = "before"
            else:
                skin = "after"
            yield from self._row(
                f"Skin {skin}", self._select(f"skin_{skin}", SKIN_STATES, v.get(f"skin_{skin}"))
            )
            yield from self._row(
                "Skin note", Input(_text(v.get(f"skin_{skin}_note")), id=f"chart-skin_{skin}_note")
            )
            if self.part == "end":
                yield Static(
                    dose_text(self.app.store, self.app.actor, self.session_id), id="chart-dose"
                )
                yield from self._row(
                    "Notes", Input(_text(v.get("notes")), id="chart-notes",
                                   placeholder="the therapist's notes on this session"),
                )  # fmt: skip
            yield Static("", id="chart-message", classes="error")
            with Horizontal(classes="buttons"):
                yield Button("Save (Ctrl+S)", id="save", variant="primary")
                yield Button("Later (Ctrl+B)", id="later")

    @staticmethod
    def _row(label: str, widget) -> ComposeResult:
        if isinstance(widget, Input):
            widget.add_class(BETWEEN_TRIALS)
        with Horizontal(classes="chart-row"):
            yield Static(label, classes="label chart-label")
            yield widget

    @staticmethod
    def _select(name: str, options: tuple[str, ...], value: object) -> Select[str]:
        current = value if isinstance(value, str) and value in options else Select.NULL
        # a stored free-text value that is not in the list stays selectable
        extra = (value,) if isinstance(value, str) and value not in options else ()
        if extra:
            current = value
        return Select([(o, o) for o in options + extra], value=current, id=f"chart-{name}")

    def on_select_changed(self, event: Select.Changed) -> None:
        if event.select.id == "chart-position_pick" and isinstance(event.value, str):
            self.query_one("#chart-positions", Input).value = event.value

    def _raw(self) -> dict[str, str | None]:
        out: dict[str, str | None] = {}
        for name in self.fields:
            widget = self.query_one(f"#chart-{name}")
            if isinstance(widget, Select):
                out[name] = None if widget.value is Select.NULL else str(widget.value)
            else:
                out[name] = widget.value  # type: ignore[attr-defined]
        return out

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "save":
            self.action_save()
        else:
            self.action_later()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.focus_next()

    def action_save(self) -> None:
        message = self.query_one("#chart-message", Static)
        try:
            save_chart(self.app.store, self.app.actor, self.session_id, chart_values(self._raw()))
        except (FormError, StoreError) as exc:
            message.update(str(exc))
            return
        self.app.notify("Session chart saved.")
        self.dismiss(True)

    def action_later(self) -> None:
        self.dismiss(False)
