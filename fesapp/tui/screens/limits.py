"""The safety-limits editor: admins edit, everyone else reads. Saving makes a new version.

Every bad field is named at once (each next to its input's label, the first one focused);
leaving with unsaved edits asks whether to drop them. Angles are in degrees. Each channel may
have its own joint-angle window (the joint that channel's muscle moves is held to it); left
empty, the patient's window applies.
"""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Grid, Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import Button, Footer, Input, Static

from fesapp.demo import DEMO_LIMITS
from fesapp.store import LimitsError, StoreError
from fesapp.store.limits import (
    DEVICE_MAX_CURRENT_MA,
    DEVICE_MAX_FREQUENCY_HZ,
    DEVICE_MAX_PULSE_WIDTH_US,
    DEVICE_MIN_FREQUENCY_HZ,
    DEVICE_MIN_PULSE_WIDTH_US,
)
from fesapp.tui import data
from fesapp.tui.forms import (
    CHANNEL_FIELDS,
    CHANNEL_JOINT_FIELDS,
    CHANNEL_WINDOW_FIELDS,
    JOINT_PLACEHOLDER,
    LIMIT_FIELDS,
    FormError,
    channel_key,
    limits_form_values,
    limits_from_form,
    limits_problems,
)
from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.widgets.topbar import TopBar


def limits_problems_text(problems: tuple[str, ...]) -> Text:
    """The current limits' problems, one line each with its fix (plain text: a fix names
    '<...>' and must not be read as markup)."""
    if not problems:
        return Text("")
    text = Text("These safety limits break today's bounds; no session can start until an admin "
                "fixes them:", style="bold red")  # fmt: skip
    for p in problems:
        text.append(f"\n • {p}", style="")
    return text


BOUNDS_TEXT = (
    f"Allowed: current 0-{DEVICE_MAX_CURRENT_MA:g} mA and pulse width 0 (off) or "
    f"{DEVICE_MIN_PULSE_WIDTH_US:g}-{DEVICE_MAX_PULSE_WIDTH_US:g} us per channel; frequency "
    f"{DEVICE_MIN_FREQUENCY_HZ:g}-{DEVICE_MAX_FREQUENCY_HZ:g} Hz; pulse-width change above 0; "
    "angle window minimum below maximum (degrees, within +-180); max session at least the max "
    "trial. A channel's own angle window (optional, both ends or neither) holds the joint its "
    "muscle moves; empty, the patient's window applies. A channel's joint (shoulder, elbow or "
    "wrist, each on one channel; optional) is the joint that muscle moves: a session puts that "
    "joint on this channel whatever order its Joints are typed in; empty, the joint at the "
    "channel's place."
)
WINDOW_PLACEHOLDER = "empty: the patient's"


def _input_id(key: str) -> str:
    return "f-" + key.replace(".", "-")


class LimitsScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+s", "save", "Save"),
        Binding("ctrl+b", "back", "Back"),
    ]

    def __init__(self, patient_id: int) -> None:
        super().__init__()
        self.patient_id = patient_id

    def compose(self) -> ComposeResult:
        editable = self.app.actor is not None and self.app.actor.is_admin
        self.code, self.limits = data.current_limits(
            self.app.store, self.app.actor, self.patient_id
        )
        self.stored_problems = data.limit_problems(self.app.store, self.app.actor, self.patient_id)
        yield TopBar("Safety limits")
        values = limits_form_values(self.limits)
        self.saved_values = values
        self.channels = tuple(c.channel for c in self.limits.channels) if self.limits else (1,)
        with VerticalScroll(classes="page"):
            yield Static(f"Safety limits of patient [b]{self.code}[/b]", classes="heading")
            if not editable:
                yield Static(
                    "Read-only: only an admin may change safety limits.",
                    id="read-only",
                    classes="warning",
                )
            with Grid(id="limits-form"):
                groups = (
                    (CHANNEL_FIELDS, ""),
                    (CHANNEL_WINDOW_FIELDS, WINDOW_PLACEHOLDER),
                    (CHANNEL_JOINT_FIELDS, JOINT_PLACEHOLDER),
                )
                for ch in self.channels:
                    for fields, placeholder in groups:
                        for name, label in fields:
                            key = channel_key(ch, name)
                            yield Static(f"Channel {ch} {label}", classes="label", markup=False)
                            yield Input(
                                values[key],
                                id=_input_id(key),
                                disabled=not editable,
                                placeholder=placeholder,
                            )
                for name, label in LIMIT_FIELDS:
                    yield Static(label, classes="label", markup=False)
                    yield Input(values[name], id=_input_id(name), disabled=not editable)
            yield Static(BOUNDS_TEXT, id="limits-bounds", classes="hint")
            yield Static(limits_problems_text(self.stored_problems), id="limits-message")
            if editable:
                with Horizontal(classes="buttons"):
                    yield Button("Save new version (Ctrl+S)", id="save", variant="primary")
        yield Footer()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "save":
            return self.app.actor is not None and self.app.actor.is_admin
        return True

    def values(self) -> dict[str, str]:
        keys = [channel_key(ch, n) for ch in self.channels
                for n, _ in CHANNEL_FIELDS + CHANNEL_WINDOW_FIELDS + CHANNEL_JOINT_FIELDS
                ]  # fmt: skip
        keys += [n for n, _ in LIMIT_FIELDS]
        return {k: self.query_one("#" + _input_id(k), Input).value for k in keys}

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "save":
            self.action_save()

    def action_save(self) -> None:
        message = self.query_one("#limits-message", Static)
        values = self.values()
        # each field is checked alone against a valid set: stored limits that today's bounds
        # refuse would make every single field look wrong
        valid = self.limits if self.limits is not None and not self.stored_problems else None
        problems = limits_problems(values, self.channels, valid or DEMO_LIMITS)
        for inp in self.query(Input):
            inp.remove_class("-invalid")
        if problems:
            lines = "\n".join(f"  • {p}" for p in problems)
            count = "1 problem" if len(problems) == 1 else f"{len(problems)} problems"
            message.update(f"[b red]Not saved ({count}):[/]\n{lines}")
            for p in problems:
                if self.query("#" + _input_id(p.field)):
                    self.query_one("#" + _input_id(p.field), Input).add_class("-invalid")
            first = problems[0].field
            if self.query("#" + _input_id(first)):
                self.query_one("#" + _input_id(first), Input).focus()
            return
        try:
            limits = limits_from_form(values, self.channels, self.limits)
        except (FormError, LimitsError) as exc:  # limits_problems already caught these
            message.update(f"[b red]Not saved:[/] {exc}")
            return
        try:
            version = data.save_limits(self.app.store, self.app.actor, self.patient_id, limits)
        except StoreError as exc:
            message.update(f"[b red]Not saved:[/] {exc}")
            return
        self.limits, self.stored_problems = limits, ()
        self.saved_values = values
        message.update(f"Saved as version {version}.")
        self.notify(f"Limits saved as version {version}.")

    def unsaved(self) -> bool:
        return self.values() != self.saved_values

    def action_back(self) -> None:
        if not self.unsaved():
            self.app.pop_screen()
            return

        def answer(drop: bool | None) -> None:
            if drop:
                self.app.pop_screen()
            else:
                self.notify("Your edits are kept: Ctrl+S saves them as a new version.")

        self.app.push_screen(
            ConfirmScreen(
                "The limits were edited but not saved. Leave and drop the edits?",
                "Drop edits and leave (Y)",
                "Keep editing (N)",
            ),
            answer,
        )
