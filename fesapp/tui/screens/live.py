"""The live session: state banner, trial keys, live plots, the selected model, the trials.

Keys (each only in the state where it makes sense; the footer greys out the others):
C calibration (trial 0, voluntary only, no stimulation; again if it was stopped) · T the next
stimulated trial (READY and calibrated only, never automatic) · R re-arm after a safe stop
(asks first) · E end the session (asks first) · P electrodes and skin check (also asked at the
start; skin after and notes are asked at the end). After each stimulated trial the comfort rating
bar (see `rating`) takes 0-9/+ or S. Space/Escape (the app's e-stop) work here as everywhere.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from fesapp.session.runner import SessionRunner, TrialSummary
from fesapp.session.setup import SessionConfig
from fesapp.session.state import State, TransitionError
from fesapp.store.statuses import COMPLETED
from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.screens.rating import RatingBar
from fesapp.tui.widgets.banner import StateBanner
from fesapp.tui.widgets.plot import LinePlot
from fesapp.tui.widgets.topbar import TopBar

POLL_S = 0.1  # live plots at 10 Hz: plenty for a 4 s movement, cheap for the UI


class RunnerEvent(Message):
    """A runner listener call ("state", "trial", "error"), carried to the UI thread."""

    def __init__(self, kind: str, data: dict[str, Any]) -> None:
        super().__init__()
        self.kind, self.data = kind, data


def model_text(summary: TrialSummary | None) -> str:
    if summary is None or summary.update is None:
        return "Selected model: none yet (after the first complete trial)"
    p = summary.update.model  # clinical mode: the fitted patient the controller uses
    switched = "  [b yellow]switched[/]" if summary.update.switched else ""
    fitted = " (fitted)" if summary.update.estimate is not None else ""
    return (
        f"Selected model{fitted} (after trial {summary.index}){switched}\n"
        f"ζ {p.zeta:.3g}   ω {p.omega:.3g} rad/s   k {p.k:.2f}   T {p.T} samples"
    )


class LiveSessionScreen(Screen[None]):
    # A held key auto-repeats: T pressed within this time after the state became READY (or a
    # trial was refused) is taken for the repeat of the previous press, not a new decision.
    REPEAT_GUARD_S: ClassVar[float] = 1.0
    # The session chart is asked at the start and at the end (tests of other flows turn it off).
    ASK_CHART: ClassVar[bool] = True

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "calibrate", "Calibrate (trial 0)"),
        Binding("t", "trial", "Start trial"),
        Binding("r", "rearm", "Re-arm"),
        Binding("e", "end", "End session"),
        Binding("p", "chart", "Electrodes"),
    ]

    def __init__(self, patient_id: int, code: str, config: SessionConfig) -> None:
        super().__init__()
        self.patient_id, self.code, self.config = patient_id, code, config
        self.busy = False  # calibration, re-arm or end in a worker
        self.shown_trials = 0
        self.ready_since = time.monotonic()

    @property
    def runner(self) -> SessionRunner:
        runner = self.app.runner
        assert runner is not None, "the live screen needs a runner"
        return runner

    def compose(self) -> ComposeResult:
        runner = self.runner
        limits = runner.limits
        ch = limits.channel(self.config.channel)
        yield TopBar("Live session")
        yield Static(
            f"Patient [b]{self.code}[/b] · session {runner.recorder.session_id} · "
            f"{self.config.mode} mode · {len(runner.engine.bank)} candidate models · "
            f"channel {self.config.channel}, {self.config.current_mA} mA",
            id="session-info",
        )
        yield StateBanner(id="banner")
        with Horizontal(id="live-panels"):
            with Vertical(id="plots"):
                yield LinePlot(
                    "Elbow angle",
                    ("reference", "angle"),
                    (limits.angle_min_rad, limits.angle_max_rad),
                    unit="rad",
                    id="angle-plot",
                )
                yield LinePlot(
                    "Stimulation",
                    ("pulse width",),
                    (0.0, ch.max_pulse_width_us),
                    unit="us",
                    colours=("orange1",),
                    id="stim-plot",
                )
            with Vertical(id="model-panel"):
                yield Static(model_text(None), id="model")
                yield Static("[b]Five lowest residuals[/b]")
                yield DataTable(id="residuals", cursor_type="none")
        yield RatingBar(self._comfort_limit_reached, id="rating")
        yield DataTable(id="trials", cursor_type="none", zebra_stripes=True)
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#residuals", DataTable).add_columns("residual", "ζ", "ω", "k", "T")
        self.query_one("#trials", DataTable).add_columns(
            "Trial", "Status", "‖e‖ ref", "‖e‖ intent", "Switch", "Model ζ/ω/k/T", "Note"
        )
        self.runner.listeners.append(self._listener)
        self.set_interval(POLL_S, self.poll)
        self.poll()
        if self.ASK_CHART:
            self.action_chart()

    def on_unmount(self) -> None:
        runner = self.app.runner
        if runner is not None and self._listener in runner.listeners:
            runner.listeners.remove(self._listener)

    def _listener(self, kind: str, data: dict[str, Any]) -> None:
        # Called on session threads: hand over to the UI thread, touch nothing here.
        self.post_message(RunnerEvent(kind, data))

    # --- keys -------------------------------------------------------------------------------
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        runner = self.app.runner
        if runner is None:
            return None
        state, free = runner.state, not self.busy
        # the voluntary trial learnt from and the map calibrated (ramp) or confirmed
        calibrated = runner.stimulation_refusal() is None
        allowed = {
            "calibrate": state in (State.SETUP, State.READY) and not calibrated,
            "trial": state is State.READY and calibrated,
            "rearm": state is State.SAFE_STOP,
            "end": state in (State.SETUP, State.READY, State.SAFE_STOP),
        }.get(action, True)
        return True if allowed and free else None

    def action_calibrate(self) -> None:
        self.busy = True
        self.refresh_bindings()
        self.calibrate()

    @work(thread=True, exclusive=True, exit_on_error=False, group="session")
    def calibrate(self) -> None:
        try:
            if not self.runner.voluntary_done:
                self.runner.calibrate()
            if self.runner.state is State.READY and self.runner.map_source is None:
                self.runner.calibrate_ramp()  # the map: stimulated trials need it (issue 12.3)
        except Exception as exc:
            self.post_message(RunnerEvent("error", {"message": str(exc)}))
        finally:
            self.app.call_from_thread(self._not_busy)

    def action_trial(self) -> None:
        if time.monotonic() - self.ready_since < self.REPEAT_GUARD_S:
            self.ready_since = time.monotonic()  # keep ignoring while the key repeats
            self.notify("The last trial has just ended: press T again to start the next one.")
            return
        try:
            self.runner.start_trial()  # its own thread; results come as listener events
        except TransitionError as exc:
            self.notify(str(exc), severity="warning")
        else:
            self.query_one(RatingBar).skip()  # going on without a rating skips it
        self.poll()

    def action_rearm(self) -> None:
        def answer(yes: bool | None) -> None:
            if yes and self.app.runner is not None and self.runner.state is State.SAFE_STOP:
                self.busy = True
                self.refresh_bindings()
                self.rearm()

        self.app.push_screen(
            ConfirmScreen(
                "Re-arm the session?\n\nCheck the patient, the electrodes and the cause of the "
                "stop first. Re-arming does not stimulate: the next trial still needs T.",
                "Re-arm (Y)",
            ),
            answer,
        )

    @work(thread=True, exclusive=True, exit_on_error=False, group="session")
    def rearm(self) -> None:
        try:
            self.runner.rearm(self.app.actor.username if self.app.actor else "therapist")
        except Exception as exc:
            self.post_message(RunnerEvent("error", {"message": f"re-arm failed: {exc}"}))
        finally:
            self.app.call_from_thread(self._not_busy)

    def action_end(self) -> None:
        def answer(yes: bool | None) -> None:
            if yes:
                self.busy = True
                self.refresh_bindings()
                self.end()

        self.app.push_screen(
            ConfirmScreen("End the session? Then you can export it.", "End session (Y)"), answer
        )

    @work(thread=True, exclusive=True, exit_on_error=False, group="session")
    def end(self) -> None:
        runner = self.runner
        try:
            runner.end(COMPLETED)  # however many trials aborted (see store.statuses)
        except Exception as exc:
            self.post_message(RunnerEvent("error", {"message": f"ending failed: {exc}"}))
            self.app.call_from_thread(self._not_busy)
            return
        self.app.call_from_thread(self._ended, runner.recorder.session_id)

    def _ended(self, session_id: int | None) -> None:
        from fesapp.tui.screens.history import HistoryScreen

        self.app.release_runner()
        self.app.switch_screen(HistoryScreen(self.patient_id, session_id, offer_export=True))
        if self.ASK_CHART and session_id is not None:
            from fesapp.tui.screens.chart import SessionChartScreen

            self.app.push_screen(SessionChartScreen(session_id, "end"))

    # --- the clinical record ------------------------------------------------------------------
    def action_chart(self) -> None:
        from fesapp.tui.screens.chart import SessionChartScreen

        session_id = self.runner.recorder.session_id
        if session_id is not None:
            self.app.push_screen(SessionChartScreen(session_id, "start"))

    def _comfort_limit_reached(self, trial: int, outcome) -> None:
        from fesapp.tui.screens.rating import store_decision

        def answer(go_on: bool | None) -> None:
            session_id = self.runner.recorder.session_id
            if session_id is not None:
                store_decision(self.app.store, self.app.actor, session_id, trial, bool(go_on))
            if not go_on and self.check_action("end", ()):
                self.busy = True
                self.refresh_bindings()
                self.end()

        self.app.push_screen(
            ConfirmScreen(
                f"Comfort {outcome.rating} is at or above this patient's limit "
                f"({outcome.comfort_limit}).\n\nCheck the patient and the skin. Continue the "
                "session?",
                "Continue (Y)",
                "End session (N)",
            ),
            answer,
        )

    def _not_busy(self) -> None:
        self.busy = False
        self.poll()

    # --- updates ----------------------------------------------------------------------------
    def on_runner_event(self, event: RunnerEvent) -> None:
        if event.kind == "error":
            self.notify(event.data.get("message", "session error"), severity="error", timeout=10)
        self.poll()

    def poll(self) -> None:
        runner = self.app.runner
        if runner is None:
            return
        banner = self.query_one("#banner", StateBanner)
        if banner.state is not runner.state:
            if runner.state is State.READY:
                self.ready_since = time.monotonic()
            banner.state = runner.state
            self.refresh_bindings()
        banner.detail = self._detail(runner)
        live = runner.live()
        if live is not None:
            self._plot(live["reference"], live["angle"], live["pulse_us"], len(live["time"]))
        if len(runner.trials) != self.shown_trials:
            self._show_trials(runner.trials[self.shown_trials :])
            self.shown_trials = len(runner.trials)

    def _detail(self, runner: SessionRunner) -> str:
        if runner.state is State.SAFE_STOP and runner.trials:
            last = runner.trials[-1]
            if last.abort_kind:
                return f"trial {last.index} stopped: {last.abort_kind} ({last.abort_detail})"
        if runner.state is State.READY:
            if runner.last_update is None:
                return "not calibrated: C runs the voluntary-only trial first"
            return f"next: trial {runner.next_trial_index}"
        return ""

    def _plot(self, reference, angle, pulse, _n: int) -> None:
        N = self.runner.engine.config.N
        ref = np.asarray(reference)[:, 0] if np.ndim(reference) == 2 else reference
        self.query_one("#angle-plot", LinePlot).set_data([ref[: len(angle)], angle[:, 0]], N)
        self.query_one("#stim-plot", LinePlot).set_data([np.asarray(pulse)[:, 0]], N)

    def _show_trials(self, summaries: list[TrialSummary]) -> None:
        table = self.query_one("#trials", DataTable)
        for s in summaries:
            table.add_row(*trial_cells(s))
            table.move_cursor(row=table.row_count - 1)
        last = summaries[-1]
        session_id = self.runner.recorder.session_id
        if last.index > 0 and session_id is not None:  # stimulated trials: ask for comfort
            self.query_one(RatingBar).ask(session_id, last.index)
        r = last.result
        self._plot(r.reference, r.angle, r.pulse_us, r.samples)
        if last.update is not None:
            self.query_one("#model", Static).update(model_text(last))
            self._show_residuals(last)

    def _show_residuals(self, summary: TrialSummary) -> None:
        table = self.query_one("#residuals", DataTable)
        table.clear()
        update, bank = summary.update, self.runner.engine.bank
        assert update is not None
        for i in update.ranking[:5]:
            p = bank[int(i)]
            table.add_row(
                f"{update.residuals[int(i)]:.4g}",
                f"{p.zeta:g}",
                f"{p.omega:g}",
                f"{p.k:g}",
                str(p.T),
            )


def trial_cells(s: TrialSummary) -> tuple[str, ...]:
    u = s.update
    model = "" if u is None else f"{u.params.zeta:g}/{u.params.omega:g}/{u.params.k:g}/{u.params.T}"
    note = "voluntary only" if s.voluntary else ""
    if s.abort_kind:
        note = f"{s.abort_kind}: {s.abort_detail}"
    return (
        str(s.index),
        s.status,
        "" if u is None else f"{u.error_reference:.3f}",
        "" if s.error_intent is None else f"{s.error_intent:.3f}",
        "yes" if u is not None and u.switched else "",
        model,
        note,
    )
