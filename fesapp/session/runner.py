"""The session runner: the state machine around trials, calibration, storage and faults.

One object per therapy session. Calls come from the TUI or the headless command; the trial loop
runs on its own thread; `estop()` may be called from any thread at any time.
"""

from __future__ import annotations

import gc
import logging
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from drivers.base import AngleSensor, DeviceFault
from fesapp.control.engine import EmmilcEngine, TrialUpdate
from fesapp.session.loop import TrialLoop, TrialResult
from fesapp.session.recording import SessionRecorder, utc
from fesapp.session.rig import Rig
from fesapp.session.schedule import PeriodicSchedule
from fesapp.session.state import State, StateMachine, TransitionError
from fesapp.session.stimmap import StimulationMap
from fesapp.session.supervisor import SafetySupervisor, SupervisorPolicy
from fesapp.store.limits import SafetyLimits
from fesapp.store.sessions import EventRecord, TrialRecord
from fesapp.store.statuses import COMPLETED

log = logging.getLogger("fesapp.session")
REALTIME_SWITCH_INTERVAL_S = 0.0005
SETTLE_PERIODS = 10  # real clock: longest wait for the reset arm's angle before a trial


# The sensor-staleness limit. The encoder sends an angle every period (10 ms); the loop drains
# the bus each sample and takes a sample's age from its frame's receive timestamp. An angle 30 ms
# old while the pulse width is held (at most one ramp step per period) is no hazard: the elbow
# moves a few hundredths of a radian in that time. A sensor silent for 100 ms is: the controller
# would stimulate blind for 10 periods. 50 ms stops well before that and lets 4 frames in a row be
# late or lost (a busy bus, a late wake-up) without aborting a therapy trial.
SENSOR_STALE_DEFAULT_S = 0.05
SENSOR_STALE_MAX_S = 0.1


@dataclass(frozen=True)
class SessionSettings:
    period_s: float = 0.01
    frequency_hz: float = 25.0
    reset_interval_s: float = 1.0  # rest between trials (simulated time in simulated runs)
    rearm_pause_s: float = 2.0  # headless automatic re-arm waits this long after a fault
    sensor_stale_s: float = SENSOR_STALE_DEFAULT_S  # oldest angle the loop may act on

    def __post_init__(self) -> None:
        validate_sensor_stale(self.sensor_stale_s, self.period_s)


def validate_sensor_stale(stale_s: float, period_s: float) -> None:
    """The staleness limit must exceed one period (every sample is at least a period old at
    worst) and must not exceed the 100 ms at which a silent sensor is a hazard."""
    if not (isinstance(stale_s, int | float) and period_s < stale_s <= SENSOR_STALE_MAX_S):
        raise ValueError(
            f"sensor staleness limit must be more than one control period "
            f"({1e3 * period_s:g} ms) and at most {1e3 * SENSOR_STALE_MAX_S:g} ms, "
            f"got {stale_s!r} s"
        )


@dataclass
class TrialSummary:
    """One trial as the therapist sees it."""

    index: int  # session trial index: 0 = voluntary-only calibration
    status: str
    abort_kind: str | None
    abort_detail: str | None
    samples: int
    update: TrialUpdate | None
    error_intent: float | None
    result: TrialResult = field(repr=False)
    voluntary: bool = False  # a voluntary-only calibration trial (the first, or its redo)

    @property
    def selected(self) -> dict[str, Any] | None:
        return None if self.update is None else self.update.params.as_dict()


Listener = Callable[[str, dict[str, Any]], None]


class SessionRunner:
    def __init__(
        self,
        rig: Rig,
        engine: EmmilcEngine,
        stimulation_map: StimulationMap,
        limits: SafetyLimits,
        recorder: SessionRecorder,
        settings: SessionSettings | None = None,
        intention: Callable[[int], np.ndarray] | None = None,
        policy: SupervisorPolicy | None = None,
    ) -> None:
        self.rig, self.engine, self.map, self.limits = rig, engine, stimulation_map, limits
        self.recorder = recorder
        self.settings = settings or SessionSettings()
        self.intention = intention  # the true intended movement, known only in simulation
        self.policy = policy or SupervisorPolicy()
        if self.policy.max_sensor_age_s is None:
            self.policy = replace(self.policy, max_sensor_age_s=self.settings.sensor_stale_s)
        self.supervisor = self._supervisor_for(stimulation_map)
        self.machine = StateMachine()
        self.trials: list[TrialSummary] = []
        self.listeners: list[Listener] = []
        self.fault_plan = None  # fesapp.session.faults.FaultPlan, for fault injection
        self._loop: TrialLoop | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()
        self._session_start = rig.clock.now()
        self.last_update: TrialUpdate | None = None
        self._switch_interval: float | None = None
        # How the stimulation map was established: "ramp" (calibrated in this session),
        # "confirmed" (a stored/configured map the therapist confirmed), None: not yet, and no
        # stimulated trial may run.
        self.map_source: str | None = None

    # --- observation ----------------------------------------------------------------------
    @property
    def state(self) -> State:
        return self.machine.state

    @property
    def next_trial_index(self) -> int:
        return len(self.trials)

    def live(self) -> dict[str, np.ndarray] | None:
        """The running trial's signals so far, or None between trials (for live plots)."""
        with self._lock:
            loop = self._loop
        return None if loop is None else loop.live()

    def _emit(self, kind: str, **data: Any) -> None:
        for listener in list(self.listeners):
            try:
                listener(kind, data)
            except Exception:  # a broken view must never break the session
                log.exception("session listener failed")

    def _go(self, state: State, reason: str = "") -> None:
        self.machine.go(state, reason)
        self._emit("state", state=state, reason=reason)

    # --- set-up ---------------------------------------------------------------------------
    def connect(self) -> None:
        """Handshake with the stimulator, configure it (nothing delivered), start the sensor."""
        rig, s = self.rig, self.settings
        rig.stimulator.connect()
        rig.stimulator.configure([c.channel for c in self.map.channels], s.frequency_hz)
        rig.sensor.start(s.period_s)
        rig.start_world(s.period_s)
        if not rig.simulated:
            # CPython hands the GIL over every 5 ms by default: a control thread woken on time
            # could wait that long behind the driver and mock threads. 0.5 ms bounds it.
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self._switch_interval, REALTIME_SWITCH_INTERVAL_S))

    def start(self, config: dict[str, Any]) -> int:
        """Record the session (configuration, bank) in the store; returns its id."""
        session_id = self.recorder.start(config, self.engine.bank.candidates)
        notice = getattr(self.rig, "notice", None)
        if notice:  # what the OS granted the real-time process, in the session's record
            self.recorder.event("note", {"detail": notice})
        return session_id

    @property
    def voluntary_done(self) -> bool:
        """A complete voluntary-only trial was learnt from (the engine's trial 1)."""
        return self.last_update is not None

    def stimulation_refusal(self) -> str | None:
        """Why a stimulated trial may not start now (None: it may, state permitting)."""
        if not self.voluntary_done:
            return "the voluntary-only calibration trial has not completed yet"
        if self.map_source is None:
            return (
                "the stimulation map is not calibrated in this session: run the stimulation "
                "ramp, or confirm the stored map"
            )
        return None

    def confirm_map(
        self,
        who: str = "therapist",
        reason: str = "stored map confirmed",
        *,
        threshold_us: float | None = None,
        gain_us: float | None = None,
    ) -> None:
        """The therapist's explicit confirmation that a map may be used without a ramp in this
        session: the configured one, or a stored one (e.g. a previous session's ramp) given by
        `threshold_us` and `gain_us`; recorded as an event."""
        if self.state not in (State.SETUP, State.READY):
            raise TransitionError(f"confirm the map between trials (now {self.state.value})")
        if threshold_us is not None or gain_us is not None:
            c = self.map.channels[0]
            stored = replace(
                c,
                threshold_us=c.threshold_us if threshold_us is None else float(threshold_us),
                gain_us=c.gain_us if gain_us is None else float(gain_us),
            )  # ChannelCalibration validates the values
            stored_map = StimulationMap((stored,))
            self.supervisor = self._supervisor_for(stored_map)  # refuses a current too high
            self.map = stored_map
        c = self.map.channels[0]
        self.map_source = "confirmed"
        self.recorder.event(
            "note",
            {
                "detail": f"stimulation map confirmed by {who}: {reason}",
                "threshold_us": c.threshold_us,
                "gain_us": c.gain_us,
                "current_mA": c.current_mA,
            },
        )

    # --- trials ---------------------------------------------------------------------------
    def calibrate(self) -> TrialSummary:
        """The voluntary-only trial (no stimulation at all), the engine's first trial: trial 0,
        or, after it was aborted, its redo under the next index, marked voluntary as well."""
        if self.voluntary_done:
            raise TransitionError("the voluntary-only calibration trial is already complete")
        self._go(State.CALIBRATION, "voluntary-only trial")
        summary = self._run(stimulate=False)
        if self.state is State.RESET_INTERVAL:
            self._go(State.READY, "calibrated")
        return summary

    def calibrate_ramp(self, rate_us_per_s: float = 50.0):
        """The slow stimulation ramp (patient relaxed) that calibrates the stimulation map.

        Within the patient's limits; stoppable at once by `estop`. Returns a RampResult and,
        when the fit succeeded, uses the calibrated map from now on."""
        from fesapp.session.calibration import RampStepper

        if self.state is not State.READY or not self.voluntary_done:
            raise TransitionError(
                f"the ramp follows the complete voluntary trial (now {self.state.value})"
            )
        self._go(State.CALIBRATION, "stimulation ramp")
        channel = self.map.channels[0]
        unit = StimulationMap((replace(channel, threshold_us=0.0, gain_us=1.0),))
        limit = self.limits.channel(channel.channel).max_pulse_width_us
        ramp = RampStepper(
            rate_us_per_s,
            self.settings.period_s,
            min(limit, channel.saturation_us),
            float(self.engine.kernel[0]),
            angle_max_rad=self.limits.angle_max_rad,
        )
        supervisor = self._supervisor_for(unit)
        N = int(self.limits.max_trial_s / self.settings.period_s) - 1
        result = self._run_loop(ramp, unit, supervisor, N, np.zeros((N, 1)), rest=True)
        k_nominal = float(np.median(self.engine.bank.k))
        outcome = replace(
            ramp.result(k_nominal, channel),
            status=result.status,
            abort_kind=result.abort_kind,
            abort_detail=result.abort_detail,
        )
        detail = {
            "ramp": outcome.as_dict(),
            "status": result.status,
            "abort": result.abort_kind,
            "rate_us_per_s": rate_us_per_s,
            "k_nominal": k_nominal,
            # the settled fit points, for whoever checks the fit later
            "points": [
                {"fraction": f, "moved_rad": a, "pulse_width_us": p}
                for f, (a, p) in sorted(ramp.points.items())
            ],
            "rest_rad": ramp.rest,
            "stopped_near_window_max": ramp.stopped_by_ceiling,
        }
        self.recorder.event("note", {"detail": "stimulation calibration", **detail})
        if not result.complete:
            self.machine.safe_stop(f"{result.abort_kind}: {result.abort_detail}")
            self._emit("state", state=State.SAFE_STOP, reason=result.abort_kind)
            return outcome
        if outcome.target_us is not None:
            self.map = StimulationMap(
                (replace(channel, threshold_us=outcome.threshold_us, gain_us=outcome.gain_us),)
            )
            self.supervisor = self._supervisor_for(self.map)
            self.map_source = "ramp"
        self._go(State.RESET_INTERVAL, "ramp done")
        self._go(State.READY, "calibrated")
        return outcome

    def _supervisor_for(self, stim_map: StimulationMap) -> SafetySupervisor:
        """The safety supervisor of this session's limits for a stimulation map."""
        return SafetySupervisor(
            self.limits, self.settings.period_s, stim_map, self.settings.frequency_hz, self.policy
        )

    def _on_loop_thread(self, run: Callable[[], TrialResult]) -> TrialResult:
        """Run one loop on its own thread and wait for it. On the real clock the garbage
        collector is held off during the trial (a full collection can stall the loop past the
        sensor staleness limit); `_run_loop` collects in the reset interval instead."""
        realtime = not self.rig.simulated
        box: dict[str, TrialResult] = {}
        thread = threading.Thread(
            target=lambda: box.setdefault("r", run()), name="fesapp-rt-loop", daemon=True
        )
        if realtime:
            gc.disable()  # collected in the reset interval, before the patient moves
        try:
            thread.start()
            thread.join()
        finally:
            if realtime:
                gc.enable()
        return box["r"]

    def _run_loop(
        self,
        stepper,
        stim_map: StimulationMap,
        supervisor: SafetySupervisor,
        N: int,
        reference: np.ndarray,
        *,
        stimulate: bool = True,
        rest: bool = False,
        trial_index: int | None = None,
    ) -> TrialResult:
        """One run of the real-time loop after the reset interval, the patient starting from
        rest: a trial (`trial_index` set, where faults may be injected) or a calibration ramp."""
        rig = self.rig
        if getattr(rig, "remote", False):
            return self._run_remote(
                stepper, stim_map, supervisor, N, reference, stimulate, rest, trial_index
            )
        if not rig.simulated:
            gc.collect()  # now, while nothing runs: it can hold the interpreter for ~100 ms
        self._rest_before_trial()
        reset_at = rig.clock.now()
        rig.begin_movement(self.engine.trial + 1, rest=rest)
        self._settle(reset_at)
        schedule = PeriodicSchedule(rig.clock, self.settings.period_s, on_advance=rig.world_tick)
        loop = TrialLoop(
            rig.stimulator, rig.sensor, supervisor, stim_map, schedule, N, self._session_start
        )
        if self.fault_plan is not None and trial_index is not None:
            stepper = self.fault_plan.prepare(trial_index, rig, loop, stepper)
        with self._lock:
            self._loop = loop
        if stimulate:
            supervisor.arm()
        try:
            return self._on_loop_thread(lambda: loop.run(stepper, reference, stimulate=stimulate))
        finally:
            supervisor.disarm()
            with self._lock:
                self._loop = None

    def _run_remote(
        self,
        stepper,
        stim_map: StimulationMap,
        supervisor: SafetySupervisor,
        N: int,
        reference: np.ndarray,
        stimulate: bool,
        rest: bool,
        trial_index: int | None,
    ) -> TrialResult:
        """The same run in the real-time process (RemoteRig): see rt_trial."""
        from fesapp.session.rt_trial import run_remote

        self._rest_before_trial()
        return run_remote(
            self, stepper, stim_map, supervisor, N, reference, stimulate, rest, trial_index
        )

    def run_trial(self) -> TrialSummary:
        """One stimulated trial, blocking until it ends (the loop runs on its own thread)."""
        if self.state is not State.READY:
            raise TransitionError(f"a trial can only start when ready (now {self.state.value})")
        refusal = self.stimulation_refusal()
        if refusal is not None:
            raise TransitionError(f"no stimulated trial: {refusal}")
        self._go(State.TRIAL, f"trial {self.next_trial_index}")
        summary = self._run(stimulate=True)
        if self.state is State.RESET_INTERVAL:
            self._go(State.READY, "trial done")
        return summary

    def start_trial(self, done: Callable[[TrialSummary], None] | None = None) -> None:
        """Start the next trial and return at once (for the TUI); `done` gets its summary."""

        def body() -> None:
            try:
                summary = self.run_trial()
            except Exception as exc:
                log.exception("trial failed")
                self._emit("error", message=str(exc))
                return
            if done:
                done(summary)

        if self._thread is not None and self._thread.is_alive():
            raise TransitionError("a trial is already running")
        if self.state is not State.READY:
            raise TransitionError(f"a trial can only start when ready (now {self.state.value})")
        refusal = self.stimulation_refusal()
        if refusal is not None:
            raise TransitionError(f"no stimulated trial: {refusal}")
        self._thread = threading.Thread(target=body, name="fesapp-trial", daemon=True)
        self._thread.start()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for a trial started with `start_trial`; False on timeout."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _run(self, stimulate: bool) -> TrialSummary:
        index = self.next_trial_index
        c = self.engine.config
        reference = (
            self.last_update.reference
            if self.last_update is not None
            else np.zeros((c.N, c.channels))
        )
        stepper = self.engine.stepper() if stimulate else None
        result = self._run_loop(
            stepper,
            self.map,
            self.supervisor,
            c.N,
            reference,
            stimulate=stimulate,
            trial_index=index,
        )
        return self._after_trial(index, result, stimulate)

    def _after_trial(self, index: int, result: TrialResult, stimulate: bool) -> TrialSummary:
        """The reset interval: learn from a complete trial, store it, decide the next state."""
        if self.state is not State.SAFE_STOP:
            self._go(State.RESET_INTERVAL, "trial ended")
        update, error_intent = None, None
        voluntary = not stimulate
        role = (
            [
                EventRecord(  # the trial's role, for reports (a redo is not trial 0)
                    "note",
                    {"role": "voluntary", "detail": "voluntary-only calibration trial"},
                )
            ]
            if voluntary
            else []
        )
        events = role + [
            EventRecord(
                "clipped",
                {
                    "channel": c.channel,
                    "kind": c.kind,
                    "first_sample": c.first_sample,
                    "count": c.count,
                    "max_requested_us": c.max_requested,
                    "limit_us": c.limit,
                },
            )
            for c in result.clips
        ]
        # The intended movement is known only for a simulated patient (mock rigs).
        intention = (
            None
            if self.intention is None
            else self.intention(self.engine.trial + 1)[: result.samples]
        )
        if result.complete:
            y = result.angle
            if intention is not None:
                error_intent = float(np.linalg.norm(intention - y))
            update = self.engine.update(result.u_applied, y)
            self.last_update = update
        else:
            kind = "estop" if result.abort_kind == "estop" else "fault"
            events.append(
                EventRecord(
                    kind,
                    {
                        "kind": result.abort_kind,
                        "detail": result.abort_detail,
                        "fault_at_s": _rel(result.fault_at, result.started_at),
                        "stop_written_at_s": _rel(result.stop_written_at, result.started_at),
                    },
                    trial_time_s=_rel(result.fault_at, result.started_at),
                )
            )
        voluntary_effort = (
            np.zeros_like(result.angle)
            if update is None
            else update.voluntary_output[: result.samples]
        )
        record = TrialRecord(
            trial_index=index,
            status=result.status,
            started_at=utc(time.time() - (result.ended_at - result.started_at)),
            ended_at=utc(),
            signals={
                "time_s": result.time,
                "reference": result.reference,
                "angle": result.angle,
                "applied_input": result.u_applied,
                "pulse_width_us": result.pulse_us.astype(np.int16),
                "current_ma": result.current_mA.astype(np.int16),
                "voluntary_effort": voluntary_effort,
            }
            | ({} if intention is None else {"intention": intention}),
            residual=None if update is None else update.residuals,
            selected_candidate=None if update is None else update.index,
            switched=False if update is None else update.switched,
            error_reference=None if update is None else update.error_reference,
            error_intent=error_intent,
            abort_reason=None if result.complete else f"{result.abort_kind}: {result.abort_detail}",
            events=events,
        )
        self.recorder.trial(record)
        summary = TrialSummary(
            index,
            result.status,
            result.abort_kind,
            result.abort_detail,
            result.samples,
            update,
            error_intent,
            result,
            voluntary,
        )
        self.trials.append(summary)
        if not result.complete:
            self.machine.safe_stop(f"{result.abort_kind}: {result.abort_detail}")
            self._emit("state", state=State.SAFE_STOP, reason=result.abort_kind)
        self._emit("trial", summary=summary)
        return summary

    # --- safety ---------------------------------------------------------------------------
    def estop(self, reason: str = "e-stop pressed") -> None:
        """Any thread, any time: stop frame on the wire now, then the safe state."""
        with self._lock:
            loop = self._loop
        if loop is not None:
            loop.request_stop("estop", reason)
        else:
            try:
                self.rig.stimulator.emergency_stop()
            except DeviceFault as exc:
                log.warning("e-stop while idle: %s", exc)
            if self.state not in (State.SAFE_STOP, State.ENDED):
                self.recorder.event("estop", {"detail": reason, "during": self.state.value})
        if self.state not in (State.ENDED,):
            self.machine.safe_stop(reason)
            self._emit("state", state=State.SAFE_STOP, reason="estop")

    def rearm(self, who: str = "therapist") -> None:
        """The therapist's explicit re-arm after a safe stop. Reconnects a reset device."""
        self._recover_devices()
        self.machine.rearm()
        self.recorder.event("note", {"detail": f"re-armed by {who}"})
        self._emit("state", state=State.READY, reason="rearm")

    def end(self, status: str = COMPLETED, reason: str | None = None) -> None:
        """End the session: stimulation off (a running trial is stopped first), the session
        closed out in the store. The devices stay open until `close`."""
        if self.state is State.ENDED:
            return
        if self._loop is not None:
            self.estop("session ended during a trial")
            self.wait(5.0)
        try:
            self.rig.stimulator.stop()
        except DeviceFault as exc:
            log.warning("stop at session end: %s", exc)
        if self.state is State.TRIAL:  # the trial thread has not finished its bookkeeping
            self.machine.safe_stop("session ended")
        self.machine.go(State.ENDED, reason or status)
        if self.recorder.session_id is not None:
            self.recorder.end(status, reason)
        self._emit("state", state=self.state, reason="ended")

    def close(self) -> None:
        """Leave the rig safe whatever happened (also on crash/exit paths)."""
        try:
            if self._loop is not None:
                self.estop("application closing")
        finally:
            self.rig.close()
            if self._switch_interval is not None:
                sys.setswitchinterval(self._switch_interval)

    # --- helpers --------------------------------------------------------------------------
    def _rest_before_trial(self) -> None:
        """The reset interval between trials; in simulated time it is simulated too, with the
        keep-alive serviced as the real-time driver thread would."""
        s, rig = self.settings, self.rig
        if not rig.simulated:
            time.sleep(min(s.reset_interval_s, 0.2))
            return
        schedule = PeriodicSchedule(rig.clock, s.period_s, on_advance=rig.world_tick)
        for _ in range(max(1, round(s.reset_interval_s / s.period_s))):
            now = schedule.wait_next()
            rig.stimulator.service(now)

    def _settle(self, reset_at: float) -> None:
        """The trial's first sample must be the arm's angle now, not the last one received
        before the reset (issue 14.3). Simulated: one period delivers the reset arm's angle to
        the driver. Real clock: see `wait_for_fresh_angle`."""
        rig, period = self.rig, self.settings.period_s
        if rig.simulated:
            now = rig.clock.advance(period)  # type: ignore[attr-defined]
            rig.world_tick(now, move_arm=False)
            rig.stimulator.service(now)
            return
        wait_for_fresh_angle(rig.sensor, reset_at, period)

    def _recover_devices(self) -> None:
        channels = [c.channel for c in self.map.channels]
        if getattr(self.rig, "remote", False):  # the devices live in the real-time process
            self.rig.recover_devices(channels, self.settings.frequency_hz)  # type: ignore[attr-defined]
        else:
            recover_devices(self.rig, channels, self.settings.frequency_hz)


def wait_for_fresh_angle(
    sensor: AngleSensor, reset_at: float, period_s: float, periods: int = SETTLE_PERIODS
) -> None:
    """Real clock, before a trial: wait for two samples received after the reset at
    `reset_at` (the first may have been in flight before it), at most `periods` periods. A
    real-clock trial otherwise read the previous trial's final angle (0.667 rad) in its first
    sample, then 0 (issue 14.3). A sensor that sends nothing is then caught by the supervisor's
    staleness check on the first sample."""
    fresh: set[float] = set()
    deadline = time.monotonic() + periods * period_s
    while len(fresh) < 2 and time.monotonic() < deadline:
        sample = sensor.latest()
        if sample is not None and sample.timestamp > reset_at:
            fresh.add(sample.timestamp)
        time.sleep(period_s / 5)


def recover_devices(rig: Rig, channels: list[int], frequency_hz: float) -> None:
    """Before re-arming: collect the device's pending faults; after a device reset
    (StimulationError, watchdog) initialise channel list mode again; after a lost link
    open the port anew (which fails if the device is really gone)."""
    from drivers.base import LinkLost
    from drivers.rehastim2 import StimulatorLinkLost

    stim = rig.stimulator
    for _ in range(10):  # each call raises at most one pending fault
        try:
            stim.service()
            break
        except (StimulatorLinkLost, LinkLost):  # any driver's lost link
            stim.close()
            stim = type(stim)(stim.url, rig.clock)  # type: ignore[attr-defined]
            stim.connect()
            rig.stimulator = stim
        except DeviceFault as exc:
            log.info("pending stimulator fault before re-arm: %s", exc)
    stim.configure(channels, frequency_hz)
    stim.stop()


def _rel(t: float | None, t0: float) -> float | None:
    return None if t is None else float(t - t0)
