"""The therapist's terminal application: screens over the store, the session runner and reports.

Safety in the UI (safety.md): while a session is live, Space is the e-stop on every screen (an
App binding with priority, so no widget, text field or dialog can swallow it), and so is Esc
while the rig stimulates or calibrates (a hand reaching for "cancel" then means "stop"). With
no session live, Space and Esc do what they do everywhere else: Space ticks a box or types a
space, Esc closes a dialog. Nothing starts stimulation except the explicit trial key in READY;
leaving the app or a crash puts the rig in the safe state and releases it (`safe_state`,
called from unmount, from the exception handler and from `run_tui`'s finally).
"""

from __future__ import annotations

import logging
import signal
from pathlib import Path
from typing import Any, ClassVar

from textual.app import App
from textual.binding import Binding, BindingType
from textual.widgets import Input

from fesapp.session.runner import SessionRunner
from fesapp.session.state import State
from fesapp.store import Actor, Store
from fesapp.store.statuses import ABORTED

log = logging.getLogger("fesapp.tui")


class FesApp(App[None]):
    CSS_PATH = "fesapp.tcss"
    TITLE = "fesapp"
    ENABLE_COMMAND_PALETTE = False
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("space", "estop", "E-STOP", priority=True, key_display="Space"),
        Binding("escape", "estop_escape", "E-STOP", priority=True, show=False),
        Binding("ctrl+q", "quit", "Quit", priority=True),
    ]

    def __init__(
        self,
        store: Store,
        *,
        mock: bool = False,
        demo_credentials: tuple[str, str] | None = None,
        realtime: bool = False,
        export_dir: str | None = None,
    ) -> None:
        super().__init__()
        self.store = store
        self.mock = mock
        self.demo_credentials = demo_credentials
        self.realtime = realtime  # mock sessions on the real clock (interactive use)
        self.export_dir = export_dir
        self.actor: Actor | None = None
        self.runner: SessionRunner | None = None
        self._safe_done = False
        self.crash: tuple[BaseException, Path | None] | None = None  # what stopped the app

    # --- screens --------------------------------------------------------------------------
    def on_mount(self) -> None:
        from fesapp.tui.screens.login import LoginScreen

        if self.mock:
            self.sub_title = "DEMO"
        self.push_screen(LoginScreen())

    def logged_in(self, actor: Actor) -> None:
        from fesapp.tui.screens.patients import PatientsScreen

        self.actor = actor
        self.switch_screen(PatientsScreen())

    def log_out(self) -> None:
        from fesapp.tui.screens.login import LoginScreen

        if self.session_live:
            self.notify("End the session before logging out.", severity="warning")
            return
        self.actor = None
        while len(self.screen_stack) > 2:  # the default screen and one on top
            self.pop_screen()
        self.switch_screen(LoginScreen())

    # --- the session the app holds ----------------------------------------------------------
    @property
    def session_live(self) -> bool:
        return self.runner is not None and self.runner.state is not State.ENDED

    def attach_runner(self, runner: SessionRunner) -> None:
        if self.session_live:
            raise RuntimeError("a session is already running")
        self.runner = runner

    def release_runner(self) -> None:
        """After the session ended: devices released, the e-stop no longer has a target."""
        runner, self.runner = self.runner, None
        if runner is not None:
            try:
                runner.close()
            except Exception:
                log.exception("closing the rig")

    # --- e-stop -----------------------------------------------------------------------------
    @property
    def stimulating(self) -> bool:
        """The rig may be stimulating now: a trial or the calibration is running."""
        runner = self.runner
        return runner is not None and runner.state in (State.TRIAL, State.CALIBRATION)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        # False lets the key through to the screen (and hides the e-stop from the footer when
        # there is nothing to stop): Space ticks the export boxes, Esc closes the dialog.
        if action == "estop":
            return self.session_live and not self._typing_between_trials()
        if action == "estop_escape":
            return self.stimulating
        return True

    def _typing_between_trials(self) -> bool:
        # Notes and the session chart are typed while nothing stimulates: there Space types
        # (Escape is the e-stop whenever the rig stimulates); in a trial or calibration Space
        # is the e-stop again.
        from fesapp.tui.screens.rating import BETWEEN_TRIALS

        focused = self.focused
        return (
            isinstance(focused, Input)
            and focused.has_class(BETWEEN_TRIALS)
            and not self.stimulating
        )

    def action_estop_escape(self) -> None:
        self.action_estop()

    def action_estop(self) -> None:
        runner = self.runner
        if runner is None or runner.state is State.ENDED:
            self.notify("No session is running: nothing to stop.", title="E-STOP")
            return
        try:
            runner.estop("e-stop key")
        except Exception as exc:  # the stop frame was attempted; say what failed
            log.exception("e-stop")
            from fesapp.tui.errors import error_message

            message = error_message(
                "The e-stop reported an error (the stop frame was attempted)", exc, "E-stop: {}"
            )
            self.notify(message, title="E-STOP", severity="error", markup=False)
        self.notify("Stimulation stopped.", title="E-STOP", severity="warning")
        self.refresh_bindings()

    # --- leaving ----------------------------------------------------------------------------
    def safe_state(self, reason: str) -> None:
        """Stop stimulation, close out the session record and release the devices. Idempotent,
        never raises: it runs on exit and crash paths."""
        runner = self.runner
        if runner is None or self._safe_done:
            return
        self._safe_done = True
        try:
            if runner.state in (State.TRIAL, State.CALIBRATION):
                runner.estop(reason)
                runner.wait(2.0)  # let the trial thread store the aborted trial
            if runner.state is not State.ENDED:
                runner.end(ABORTED, reason)  # quitting or a crash ends the session
        except Exception:
            log.exception("safe state on %s", reason)
        finally:
            try:
                runner.close()
            except Exception:
                log.exception("closing the rig on %s", reason)

    def _handle_exception(self, error: Exception) -> None:
        # A crash anywhere in the UI: the rig goes safe before Textual tears the app down.
        self.safe_state(f"application error: {error!r}")
        from fesapp.crashlog import write_crash_log

        try:
            log_path: Path | None = write_crash_log(error, "tui")
        except (OSError, ValueError):
            log_path = None
        self.crash = (error, log_path)
        super()._handle_exception(error)
        # Textual would print the traceback with its local variables (passwords, patient
        # codes) on the terminal; it is in the private crash log instead (`run_tui` says where).
        self._exit_renderables.clear()

    def on_unmount(self) -> None:
        self.safe_state("application closed")

    async def action_quit(self) -> None:
        if self.session_live:
            from fesapp.tui.screens.confirm import ConfirmScreen

            def answer(yes: bool | None) -> None:
                if yes:
                    self.safe_state("therapist quit")
                    self.exit()

            self.push_screen(
                ConfirmScreen("A session is running. Stop it and quit?", "Stop and quit (Y)"),
                answer,
            )
            return
        self.exit()


def run_tui(
    store: Store,
    *,
    mock: bool = False,
    demo_credentials: tuple[str, str] | None = None,
    realtime: bool = False,
    **kwargs: Any,
) -> tuple[BaseException, Path | None] | None:
    """Run the app in this terminal; whatever happens, the rig ends in the safe state. Returns
    the unexpected error that stopped the app, if one did, with the crash log holding it."""
    app = FesApp(store, mock=mock, demo_credentials=demo_credentials, realtime=realtime, **kwargs)

    def on_signal(signum: int, _frame: object) -> None:
        # Terminal closed or the process asked to stop: the rig first, then leave.
        app.safe_state(f"signal {signal.Signals(signum).name}")
        raise SystemExit(128 + signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        app.run()
    finally:
        app.safe_state("application exit")
        for s, handler in previous.items():
            signal.signal(s, handler)
    return app.crash
