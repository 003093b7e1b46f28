"""The line at the top of every screen: where you are, who is logged in, and DEMO."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Static


class TopBar(Horizontal):
    """Title, user and the DEMO marker (mock mode: simulated devices, demo database)."""

    DEFAULT_CLASSES = "topbar"

    def __init__(self, title: str) -> None:
        super().__init__()
        self.title = title

    def compose(self) -> ComposeResult:
        app = self.app
        yield Static(f"fesapp · {self.title}", classes="topbar-title")
        actor = getattr(app, "actor", None)
        if actor is not None:
            yield Static(f"{actor.username} ({actor.role})", classes="topbar-user")
        if getattr(app, "mock", False):
            yield Static(" DEMO · simulated devices ", classes="demo-badge")
