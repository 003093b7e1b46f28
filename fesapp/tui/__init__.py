"""The therapist's terminal UI (Textual): login, patients, limits, live session, history.

It calls fesapp.session, fesapp.store and fesapp.report and never does control math or device
IO itself; long work runs in workers. Nothing below fesapp.tui imports Textual (import test).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fesapp.tui.app import FesApp, run_tui

__all__ = ["FesApp", "run_tui"]


def __getattr__(name: str):
    # Lazy: `import fesapp.tui.forms` (no Textual) must not pull in the app.
    if name in __all__:
        from fesapp.tui import app

        return getattr(app, name)
    raise AttributeError(name)
