"""The live session: state banner, trial keys, live plots, the selected model, the trials.

Keys (each only in the state where it makes sense; the footer shows only the keys that work
now, and a key pressed at the wrong time says why): C calibration (the voluntary-only trial 0,
then the stimulation ramp that calibrates the map, as headless sessions do; after a stop, what
is left of it) · T the next stimulated trial (READY and calibrated only, never automatic) ·
R re-arm after a safe stop (asks first) · E end the session (asks first) · P electrodes and skin
check (also asked at the start; skin after and notes are asked at the end). After each
stimulated trial the comfort rating bar (see `rating`) takes 0-9/+ or S. Space is the e-stop
here as on every screen (Esc too while stimulating).
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
from textual import events, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.message import Message
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from fesapp.session import events as session_events
from fesapp.session.runner import SessionRunner
from fesapp.session.safety.calibration import RampResult
from fesapp.session.setup import SessionConfig
from fesapp.session.state import State, TransitionError
from fesapp.session.trial.record import TrialSummary
from fesapp.store.statuses import COMPLETED
from fesapp.tui.errors import error_message
from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.screens.live_text import (
    Progress,
    detail_text,
    guidance,
    joint_trial_cells,
    missing_text,
    ramp_text,
    refusal,
    stop_text,
    trial_cells,
)
from fesapp.tui.screens.rating import RatingBar
from fesapp.tui.widgets.banner import StateBanner
from fesapp.tui.widgets.live_plots import LivePlots
from fesapp.tui.widgets.model_panel import ModelPanel
from fesapp.tui.widgets.topbar import TopBar
from fesapp.tui.widgets.trial_table import (
    add_joint_trial_columns,
    add_trial_columns,
    add_trial_row,
)
from fesapp.units import deg

POLL_S = 0.1  # live plots at 10 Hz: plenty for a 4 s movement, cheap for the UI


class RunnerEvent(Message):
    """A runner's event (fesapp.session.events), carried to the UI thread."""

    def __init__(self, event: session_events.RunnerEvent) -> None:
        super().__init__()
        self.event = event


class LiveSessionScreen(Screen[None]):
    # A held key auto-repeats: T pressed within this time after the state became READY (or a
    # trial was refused) is taken for the repeat of the previous press, not a new decision.
    REPEAT_GUARD_S: ClassVar[float] = 1.0
    # The session chart is asked at the start and at the end (tests of other flows turn it off).
    ASK_CHART: ClassVar[bool] = True

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "calibrate", "Calibrate"),
        Binding("t", "trial", "Start trial"),
        Binding("r", "rearm", "Re-arm"),
        Binding("e", "end", "End session"),
        Binding("p", "chart", "Electrodes"),
    ]
    KEYS: ClassVar[dict[str, str]] = {"c": "calibrate", "t": "trial", "r": "rearm", "e": "end"}

    def __init__(self, patient_id: int, code: str, config: SessionConfig) -> None:
        super().__init__()
        self.patient_id, self.code, self.config = patient_id, code, config
        self.busy = False  # calibration, re-arm or end in a worker
        self.shown_trials = 0
        self.ready_since = time.monotonic()
        self.ramp: RampResult | None = None
        self.ramp_done = False
        self.ramp_aborted = False
        self._ramp_lines: dict[str, str] = {}  # a multi-joint session's ramps, by joint

    @property
    def runner(self) -> SessionRunner:
        runner = self.app.runner
        assert runner is not None, "the live screen needs a runner"
        return runner

    @property
    def period_s(self) -> float:
        return self.config.Ts

    @property
    def joints(self) -> tuple[str, ...]:
        """A multi-joint session's joints (issue 25), in channel order; () for the elbow."""
        return tuple(j.joint for j in self.runner.joints)

    def compose(self) -> ComposeResult:
        runner = self.runner
        limits = runner.limits
        if self.joints:
            channels = [limits.channel(j.channel) for j in runner.joints]
            max_pw = max(c.max_pulse_width_us for c in channels)
            what = (
                f"{runner.engine.candidates} candidate models ({len(self.joints)} joints) · "
                + ", ".join(f"{j.joint} ch {j.channel}" for j in runner.joints)
            )
            clinical = self.config.mode == "clinical"
        else:
            max_pw = limits.channel(self.config.channel).max_pulse_width_us
            what = f"{len(runner.engine.bank)} candidate models · channel {self.config.channel}"
            clinical = runner.engine.clinical is not None
        yield TopBar("Live session")
        yield Static(
            f"Patient [b]{self.code}[/b] · session {runner.recorder.session_id} · "
            f"{self.config.mode} mode · {what}, {self.config.current_mA} mA · "
            f"trial {self.config.N * self.config.Ts:g} s",
            id="session-info",
        )
        yield StateBanner(id="banner")
        with Horizontal(id="live-panels"):
            # the plot holds every joint's own window (the channel's, else the patient's)
            windows = [limits.angle_window(j.channel) for j in runner.joints] or [
                limits.angle_window(self.config.channel)
            ]
            lo, hi = min(w[0] for w in windows), max(w[1] for w in windows)
            angles = (round(deg(lo)), round(deg(hi)))
            yield LivePlots(angles, max_pw, joints=self.joints, id="plots")
            yield ModelPanel(self.period_s, clinical, joints=self.joints, id="model-panel")
        yield RatingBar(self._comfort_limit_reached, id="rating")
        yield DataTable(id="trials", cursor_type="none", zebra_stripes=True)
        yield Footer()

    def on_mount(self) -> None:
        if self.joints:
            add_joint_trial_columns(self.query_one("#trials", DataTable), self.joints)
        else:
            add_trial_columns(self.query_one("#trials", DataTable))
        self.runner.listeners.append(self._listener)
        self.set_interval(POLL_S, self.poll)
        self.poll()
        if self.ASK_CHART:
            self.action_chart()

    def on_unmount(self) -> None:
        runner = self.app.runner
        if runner is not None and self._listener in runner.listeners:
            runner.listeners.remove(self._listener)

    def _listener(self, event: session_events.RunnerEvent) -> None:
        # Called on session threads: hand over to the UI thread, touch nothing here.
        self.post_message(RunnerEvent(event))

    # --- keys -------------------------------------------------------------------------------
    def progress(self) -> Progress | None:
        runner = self.app.runner
        if runner is None:
            return None
        # the runner decides: the voluntary trial learnt from, the map calibrated or confirmed
        mapped = runner.map_source is not None
        return Progress(runner.state, runner.voluntary_done, mapped, self.busy)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "chart":  # no form over the live plots while the rig stimulates
            return not self.app.stimulating
        if action not in self.KEYS.values():
            return True
        progress = self.progress()
        # False hides the key from the footer: it shows only the keys that work now.
        return progress is not None and refusal(action, progress) is None

    def on_key(self, event: events.Key) -> None:
        # A session key pressed when it does not work: say why instead of doing nothing.
        action = self.KEYS.get(event.key)
        progress = self.progress()
        if action is None or progress is None:
            return
        why = refusal(action, progress)
        if why is not None:
            event.stop()
            self.notify(why, severity="warning", timeout=4)

    def action_calibrate(self) -> None:
        self.busy = True
        self.refresh_bindings()
        self.poll()
        self.calibrate(run_voluntary=not self.runner.voluntary_done)

    @work(thread=True, exclusive=True, exit_on_error=False, group="session")
    def calibrate(self, run_voluntary: bool) -> None:
        """The calibration as headless sessions run it: the voluntary-only trial 0, then (when
        it completed) the slow stimulation ramp that calibrates the stimulation map."""
        runner = self.runner
        try:
            if run_voluntary:
                runner.calibrate()
            # a voluntary trial with missing samples is not learnt from: the banner asks for
            # it again (the therapist presses C; deliberately not redone automatically as by
            # runner.calibrate_until_learnt), and the ramp waits for a learnt one
            if runner.joints:  # one channel at a time, each joint's ramp in turn
                self._joint_ramps()
            elif (
                runner.state is State.READY and runner.voluntary_done and runner.map_source is None
            ):
                ramp = runner.calibrate_ramp()  # stimulated trials need the map (12.3)
                aborted = runner.state is State.SAFE_STOP
                self.app.call_from_thread(self._ramp_finished, ramp, aborted)
        except Exception as exc:
            message = error_message("The calibration failed", exc, "Calibration stopped: {}")
            self.post_message(RunnerEvent(session_events.SessionError(message)))
        finally:
            self.app.call_from_thread(self._not_busy)

    def _joint_ramps(self) -> None:
        """On the calibration worker: the ramps of the joints not calibrated yet, one after
        the other, while the session stays ready (a stop ends them; C goes on from there)."""
        runner = self.runner
        for j in list(runner.joints_to_ramp):
            if not (runner.state is State.READY and runner.voluntary_done):
                return
            spec = runner.joints[j]
            ramp = runner.calibrate_ramp(joint=j)
            aborted = runner.state is State.SAFE_STOP
            self._ramp_lines[spec.joint] = f"{spec.joint}: {ramp_text(ramp, aborted)}"
            self.app.call_from_thread(self._joint_ramp_finished, ramp, aborted)
            if aborted or ramp.target_us is None:
                return

    def _joint_ramp_finished(self, ramp: RampResult, aborted: bool) -> None:
        runner = self.runner
        self.ramp, self.ramp_aborted = ramp, aborted
        self.ramp_done = runner.map_source is not None
        self.query_one(ModelPanel).show_ramps(list(self._ramp_lines.values()))
        if not aborted and ramp.target_us is None:
            self.notify(ramp_text(ramp), severity="warning", timeout=10)

    def _ramp_finished(self, ramp: RampResult, aborted: bool) -> None:
        self.ramp, self.ramp_done, self.ramp_aborted = ramp, not aborted, aborted
        self.query_one(ModelPanel).show_ramp(ramp, aborted)
        if not aborted and ramp.target_us is None:
            self.notify(ramp_text(ramp), severity="warning", timeout=10)

    def action_trial(self) -> None:
        if time.monotonic() - self.ready_since < self.REPEAT_GUARD_S:
            self.ready_since = time.monotonic()  # keep ignoring while the key repeats
            self.notify("The last step has just ended: press T again to start the next trial.")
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
            message = error_message("The re-arm failed", exc, "Re-arm failed: {}")
            self.post_message(RunnerEvent(session_events.SessionError(message)))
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
            message = error_message("The session could not be ended", exc, "Ending failed: {}")
            self.post_message(RunnerEvent(session_events.SessionError(message)))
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
        self.refresh_bindings()
        self.poll()

    # --- updates ----------------------------------------------------------------------------
    def on_runner_event(self, message: RunnerEvent) -> None:
        match message.event:
            case session_events.SessionError(exc=BaseException() as exc):  # from the trial's thread
                text = error_message("The trial failed", exc, "Trial stopped: {}")
                self.notify(text, severity="error", timeout=10, markup=False)
            case session_events.SessionError(message=text):  # already worded by this screen
                self.notify(text, severity="error", timeout=10, markup=False)
            case session_events.StateChanged() | session_events.TrialEnded():
                pass  # the poll below shows the state and the trial table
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
        progress = self.progress()
        assert progress is not None
        banner.hint = guidance(progress)
        live = runner.live()
        banner.detail = detail_text(
            runner, live, self.config.N, self.period_s, self.ramp_done, self.ramp_aborted
        )
        if live is not None:
            self._plot_live(runner, live)
        if len(runner.trials) != self.shown_trials:
            new = runner.trials[self.shown_trials :]
            self.shown_trials = len(runner.trials)
            self._show_trials(new)

    def _plot_live(self, runner: SessionRunner, live: dict[str, np.ndarray]) -> None:
        """The running trial: its whole reference from the start, the angle so far."""
        N = self.config.N
        if runner.state is State.TRIAL and runner.last_update is not None:
            reference = runner.last_update.reference  # what this trial tracks, all of it
        else:
            reference = live["reference"]
        n = len(live["time"])
        if runner.state is State.CALIBRATION and runner.last_update is not None:
            N = max(n, int(runner.limits.max_trial_s / self.period_s) - 1)  # the ramp
        self.query_one(LivePlots).show(reference, live["angle"], live["pulse_us"], N)

    def _show_trials(self, summaries: list[TrialSummary]) -> None:
        table = self.query_one("#trials", DataTable)
        for s in summaries:
            cells = (
                joint_trial_cells(s, self.period_s) if s.joints else trial_cells(s, self.period_s)
            )
            add_trial_row(table, cells)
            table.move_cursor(row=table.row_count - 1)
        last = summaries[-1]
        session_id = self.runner.recorder.session_id
        if not last.voluntary and session_id is not None:  # stimulated trials: ask for comfort
            self.query_one(RatingBar).ask(session_id, last.index)
        r = last.result
        self.query_one(LivePlots).show(r.reference, r.angle, r.pulse_us, self.config.N)
        if last.update is not None and self.joints:
            banks = [e.bank for e in self.runner.engine.engines]
            self.query_one(ModelPanel).show_joints(last, banks)
        elif last.update is not None:
            self.query_one(ModelPanel).show_trial(last, self.runner.engine.bank)
        if last.abort_kind:
            self.notify(stop_text(last), title="Trial stopped", severity="error", timeout=15)
        for s in summaries:
            if missing_text(s):
                self.notify(missing_text(s), title="Samples missed", severity="warning", timeout=15)
