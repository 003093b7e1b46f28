"""The large session state banner: what the rig is doing, readable from across the room."""

from __future__ import annotations

from textual.reactive import reactive
from textual.widgets import Static

from fesapp.session.state import State

# state -> (headline, hint, css class)
BANNER: dict[State, tuple[str, str, str]] = {
    State.SETUP: ("NOT CALIBRATED", "C: voluntary-only trial 0 (no stimulation)", "setup"),
    State.CALIBRATION: ("CALIBRATING", "voluntary only, no stimulation", "calibration"),
    State.READY: ("READY", "", "ready"),  # the screen says which key works (calibrated?)
    State.TRIAL: ("STIMULATING", "Space: E-STOP", "stimulating"),
    State.RESET_INTERVAL: ("RESET INTERVAL", "no stimulation, learning from the trial", "reset"),
    State.SAFE_STOP: ("SAFE STOP", "stimulation stopped · R: re-arm", "safe-stop"),
    State.ENDED: ("SESSION ENDED", "no stimulation", "ended"),
}


class StateBanner(Static):
    """Shows `state` in big coloured letters; one CSS class per state."""

    state: reactive[State] = reactive(State.SETUP)
    detail: reactive[str] = reactive("")
    hint: reactive[str] = reactive("")  # the screen's key guidance; the state's default if ""

    def render(self) -> str:
        headline, default, _ = BANNER[self.state]
        hint = self.hint or default
        extra = f"\n{self.detail}" if self.detail else ""
        return f"[b]{headline}[/b]\n{hint}{extra}"

    def watch_state(self, old: State, new: State) -> None:
        self.remove_class(BANNER[old][2])
        self.add_class(BANNER[new][2])

    def on_mount(self) -> None:
        self.add_class(BANNER[self.state][2])
