"""The session runner: the state machine around trials, calibration, storage and faults.

One object per therapy session. Calls come from the TUI or the headless command; each trial is
planned here (`trial.plan.TrialPlan`) and run by the rig (`rigs.rig.Rig.run_trial`): on a thread
of this process or in the real-time process, through the same set-up (`trial.setup`).
`estop()` may be called from any thread at any time. Settings live in settings, the stored trial in
trial.record, the ramp in trial.ramp, device recovery in recover.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from drivers.errors import DeviceFault
from fesapp.control.engine import EmmilcEngine, TrialUpdate
from fesapp.session.events import Listener, RunnerEvent, SessionError, StateChanged, TrialEnded
from fesapp.session.faults import FaultPlan
from fesapp.session.joints import JointSpec
from fesapp.session.rigs.rig import Rig, RunningTrial
from fesapp.session.safety.calibration import RampResult
from fesapp.session.safety.stimmap import StimulationMap
from fesapp.session.safety.supervisor import SafetySupervisor, SupervisorPolicy
from fesapp.session.settings import (
    REALTIME_SWITCH_INTERVAL_S,
    SessionSettings,
)
from fesapp.session.state import State, StateMachine, TransitionError
from fesapp.session.trial.loop import TrialResult
from fesapp.session.trial.missing import INTERPOLATED, assess, interpolate
from fesapp.session.trial.plan import Stepper, TrialPlan
from fesapp.session.trial.ramp import CalibrationRamp
from fesapp.session.trial.record import (
    TrialSummary,
    effort_fields,
    joints_effort,
    joints_trial_record,
    trial_record,
)
from fesapp.session.trial.recording import SessionRecorder
from fesapp.store.limits import SafetyLimits
from fesapp.store.statuses import COMPLETED

REST_POSE_S = 1.0  # the rest-pose zeroing window (the IMU joints)

log = logging.getLogger("fesapp.session")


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
        joints: tuple[JointSpec, ...] = (),
    ) -> None:
        self.rig, self.engine, self.map, self.limits = rig, engine, stimulation_map, limits
        # a multi-joint session (session.joints): engine is a MultiJointEngine, the map's j-th
        # channel (the one joint_channels chose) drives joint j; empty: the single-joint session
        self.joints = joints
        self._ramped: set[int] = set()  # multi-joint: the joints whose ramp calibrated a map
        # multi-joint: each joint's last successful ramp, every joint's angles (the coupling)
        self._ramp_angles: dict[int, np.ndarray] = {}
        self.coupling: dict[str, Any] | None = None  # the ramps' coupling calibration (its record)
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
        self.fault_plan: FaultPlan | None = None  # for fault injection
        self._loop: RunningTrial | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()
        self._session_start = rig.clock.now()
        self.last_update: TrialUpdate | None = None
        self.engine_trials: dict[int, int] = {}  # engine trial number -> session trial index
        self._switch_interval: float | None = None
        # How the stimulation map was established: "ramp" (calibrated in this session),
        # "confirmed" (a stored/configured map the therapist confirmed), None: not yet, and no
        # stimulated trial may run.
        self.map_source: str | None = None
        self.rest_pose: dict[str, Any] | None = None  # the last rest-pose zeroing (IMU joints)
        self._pending_notes: list[dict[str, Any]] = []  # events before the session's record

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

    def _emit(self, event: RunnerEvent) -> None:
        for listener in list(self.listeners):
            try:
                listener(event)
            except Exception:  # a broken view must never break the session
                log.exception("session listener failed")

    def _go(self, state: State, reason: str = "") -> None:
        self.machine.go(state, reason)
        self._emit(StateChanged(state, reason))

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
        if self.joints:  # every joint's bank, joint by joint (session-wide indices)
            banks = [e.bank.candidates for e in self.engine.engines]
            session_id = self.recorder.start(config, None, joint_banks=banks)
        else:
            session_id = self.recorder.start(config, self.engine.bank.candidates)
        notice = self.rig.notice
        if notice:  # what the OS granted the real-time process, in the session's record
            self.recorder.event("note", {"detail": notice})
        for detail in self._pending_notes:  # e.g. the rest-pose zeroing after connect
            self.recorder.event("note", detail)
        self._pending_notes.clear()
        return session_id

    def zero_rest_pose(self, duration_s: float = REST_POSE_S) -> dict[str, Any] | None:
        """The rest-pose zeroing of the IMU joints (docs/imu.md): the patient holds the
        protocol's rest pose for `duration_s`; each IMU joint's relative rotation is averaged
        and its angle measured from there. Between trials only (after connect, before the
        voluntary trial; again by `rearm` after a device restart). Recorded as a session event
        (note) with each joint's paired samples and residual motion (the largest deviation
        from the mean, deg), at once or, before the session is recorded, by `start`. A moved arm:
        RestPoseError (drivers.xsens.angle_sensor) naming the joint and the movement, recorded
        too; the joints keep their earlier zero, if any. None: no IMU joint."""
        if self.state not in (State.SETUP, State.READY, State.SAFE_STOP):
            raise TransitionError(f"zero the rest pose between trials (now {self.state.value})")
        zero = getattr(self.rig, "zero_rest_pose", None)
        if zero is None or not self.rig.imu_joints():  # type: ignore[attr-defined]
            return None
        from drivers.xsens.angle_sensor import RestPoseError

        try:
            rests = zero(duration_s, self.settings.period_s)
        except RestPoseError as exc:
            self._note({"detail": f"rest-pose zeroing refused: {exc}",
                        "motion_deg": exc.motion_deg, "duration_s": duration_s})  # fmt: skip
            raise
        joints = [
            {"joint": j, "samples": r.samples, "motion_deg": round(r.motion_deg, 3),
             "duration_s": r.duration_s}
            for j, r in rests
        ]  # fmt: skip
        worst = max(j["motion_deg"] for j in joints)
        detail = {
            "detail": f"rest pose zeroed ({', '.join(j['joint'] for j in joints)}): residual "
            f"motion {worst:.2f} deg at most over {duration_s:g} s",
            "rest_pose": joints,
            "residual_motion_deg": worst,
        }
        self._note(detail)
        self.rest_pose = detail
        return detail

    def _note(self, detail: dict[str, Any]) -> None:
        if self.recorder.session_id is None:  # type: ignore[attr-defined]
            self._pending_notes.append(detail)
        else:
            self.recorder.event("note", detail)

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
        if (threshold_us is not None or gain_us is not None) and self.joints:
            raise TransitionError("a stored map of one channel cannot serve several joints")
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
        detail: dict[str, Any] = {
            "detail": f"stimulation map confirmed by {who}: {reason}",
            "threshold_us": c.threshold_us,
            "gain_us": c.gain_us,
            "current_mA": c.current_mA,
        }
        if self.joints:
            detail["channels"] = [
                {"channel": ch.channel, "threshold_us": ch.threshold_us, "gain_us": ch.gain_us,
                 "current_mA": ch.current_mA}
                for ch in self.map.channels
            ]  # fmt: skip
        self.recorder.event("note", detail)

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

    def calibrate_until_learnt(
        self, tries: int, each: Callable[[TrialSummary], None] | None = None
    ) -> TrialSummary:
        """The voluntary-only trial (`calibrate`), run again while it completes but is not
        learnt from (missing samples: a host stall), `tries` runs at most. Returns the last
        run's summary: learnt from (`voluntary_done`); aborted or ended in a safe stop (for the
        caller to re-arm or end, as after any abort); or the last of `tries` complete runs none
        of which was learnt from. `each` gets every run's summary as it ends."""
        if tries < 1:
            raise ValueError(f"tries must be at least 1, got {tries}")
        for _ in range(tries):
            summary = self.calibrate()
            if each is not None:
                each(summary)
            if self.voluntary_done or not summary.result.complete or self.state is not State.READY:
                break
        return summary

    def calibrate_ramp(self, rate_us_per_s: float = 50.0, joint: int | None = None) -> RampResult:
        """The slow stimulation ramp (patient relaxed) that calibrates the stimulation map.

        Within the patient's limits; stoppable at once by `estop`. Returns a RampResult and,
        when the fit succeeded, uses the calibrated map from now on. A multi-joint session
        ramps one channel at a time (`joint` j: channel j, watched on joint j's angle, every
        joint held to the window); its map counts as calibrated once every joint's ramp found
        its target movement (`joints_to_ramp`)."""
        if self.state is not State.READY or not self.voluntary_done:
            raise TransitionError(
                f"the ramp follows the complete voluntary trial (now {self.state.value})"
            )
        if self.joints and joint not in range(len(self.joints)):
            raise TransitionError(
                f"a multi-joint session ramps one joint at a time: joint 0 to "
                f"{len(self.joints) - 1}, got {joint!r}"
            )
        j = joint or 0
        engine = self.engine.engines[j] if self.joints else self.engine
        self._go(State.CALIBRATION, "stimulation ramp")
        ramp = CalibrationRamp(
            self.map.channels[j],
            self.limits,
            self.settings.period_s,
            float(engine.kernel[0]),
            float(np.median(engine.bank.k)),
            rate_us_per_s,
            self.map.channels,
        )
        supervisor = self._supervisor_for(ramp.unit_map)
        result = self._run_loop(
            ramp.loop_stepper, ramp.unit_map, supervisor, ramp.N, ramp.reference(), rest=True,
            joint=joint,
        )  # fmt: skip
        outcome = ramp.outcome(result)
        detail = ramp.record(outcome, result)
        if self.joints:
            detail["joint"] = self.joints[j].joint
        self.recorder.event("note", {"detail": "stimulation calibration", **detail})
        if not result.complete:
            self.machine.safe_stop(f"{result.abort_kind}: {result.abort_detail}")
            self._emit(StateChanged(State.SAFE_STOP, result.abort_kind or ""))
            return outcome
        calibrated = ramp.calibrated_map(outcome)
        if calibrated is not None and self.joints:
            channels = list(self.map.channels)
            channels[j] = calibrated.channels[0]
            self.map = StimulationMap(tuple(channels))
            self.supervisor = self._supervisor_for(self.map)
            self._ramped.add(j)
            self._ramp_angles[j] = np.asarray(result.angle, dtype=float)[: result.samples]
            if not self.joints_to_ramp:
                self.map_source = "ramp"
                self._calibrate_coupling()
        elif calibrated is not None:
            self.map = calibrated
            self.supervisor = self._supervisor_for(calibrated)
            self.map_source = "ramp"
        self._go(State.RESET_INTERVAL, "ramp done")
        self._go(State.READY, "calibrated")
        return outcome

    def _calibrate_coupling(self) -> None:
        """A multi-joint session, every joint ramped: the arm's coupling from the ramps (the
        relaxed joints' motion, fesapp.control.multijoint.coupling_fit), so that each joint's
        controller and k see its own muscle rather than the other joints' motion; recorded as
        a session note. Ramps that do not determine it (a joint that did not move) leave the
        joints decentralised, said so in the note."""
        from fesapp.control.multijoint.coupling_fit import CouplingFitError, coupling_from_ramps

        angles = {j: a for j, a in self._ramp_angles.items() if a.ndim == 2}
        try:
            calibration = coupling_from_ramps(angles, self.settings.period_s)
        except CouplingFitError as exc:
            self.coupling = {"calibrated": False, "reason": str(exc)}
            self.recorder.event("note", {"detail": "coupling calibration", **self.coupling})
            return
        relearnt = self.engine.calibrate_coupling(calibration)
        if relearnt is not None:  # the voluntary trial learnt again, decoupled
            self.last_update = relearnt
        self.coupling = {
            "calibrated": True,
            "joints": [j.joint for j in self.joints],
            **calibration.as_dict(),
            "relearnt_trials": 0 if relearnt is None else relearnt.trial,
        }
        self.recorder.event("note", {"detail": "coupling calibration", **self.coupling})

    @property
    def joints_to_ramp(self) -> list[int]:
        """A multi-joint session: the joints whose channel's ramp has not found its target
        movement yet, in order (empty for a single-joint session)."""
        return [j for j in range(len(self.joints)) if j not in self._ramped]

    def _supervisor_for(self, stim_map: StimulationMap) -> SafetySupervisor:
        """The safety supervisor of this session's limits for a stimulation map."""
        return SafetySupervisor(
            self.limits, self.settings.period_s, stim_map, self.settings.frequency_hz, self.policy
        )

    def _run_loop(
        self,
        stepper: Stepper | None,
        stim_map: StimulationMap,
        supervisor: SafetySupervisor,
        N: int,
        reference: np.ndarray,
        *,
        stimulate: bool = True,
        rest: bool = False,
        trial_index: int | None = None,
        joint: int | None = None,
    ) -> TrialResult:
        """One run of the real-time loop after the reset interval, the patient starting from
        rest: a trial (`trial_index` set, where faults may be injected) or a calibration ramp.
        While it runs, `_loop` is its handle, so `estop()` and `live()` reach it."""
        plan = TrialPlan(
            stepper,
            stim_map,
            supervisor,
            N,
            np.asarray(reference),
            stimulate,
            rest,
            trial_index,
            self.engine.trial + 1,
            self._session_start,
            self.settings.period_s,
            self.settings.reset_interval_s,
            joint,
        )
        return self.rig.run_trial(plan, self.fault_plan, self._set_running)

    def _set_running(self, trial: RunningTrial | None) -> None:
        with self._lock:
            self._loop = trial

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
                self._emit(SessionError(str(exc), exc))  # a UI words it for the user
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
        # The intended movement is known only for a simulated patient (mock rigs).
        intention = (
            None
            if self.intention is None
            else self.intention(self.engine.trial + 1)[: result.samples]
        )
        planned = self.last_update  # what the update before said this trial would be
        # Missed deadlines (trial.missing): a short gap is interpolated for learning; any other
        # trial with missing samples is not learnt from (no update: the next trial repeats
        # this one's plan, and no k is measured on it). Its record keeps the angles as NaN.
        missing = assess(
            result.missing, result.period_s or self.settings.period_s, _is_check(planned)
        )
        if result.complete and missing.learnable:
            y = result.angle
            if missing.use == INTERPOLATED:
                y = interpolate(result.angle, result.missing)
            if intention is not None:
                error_intent = float(np.linalg.norm(intention - y))
            update = self.engine.update(result.u_applied, y)
            self.last_update = update
            self.engine_trials[update.trial] = index
        if missing.count:
            log.info("trial %d: %s", index, missing.sentence(result.complete))
        if self.joints:
            record, joint_trials = joints_trial_record(
                index, result, update, planned, intention, error_intent, voluntary, missing,
                self.joints, self.engine_trials, self._bank_offsets(),
            )  # fmt: skip
            effort = joints_effort(record)
        else:
            joint_trials = ()
            effort = effort_fields(update, planned, voluntary, self.engine_trials)
            record = trial_record(
                index, result, update, intention, error_intent, voluntary, effort, missing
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
            effort["k_measured_trial"],
            effort["assistance"],
            bool(effort["check_trial"]),
            missing,
            joints=joint_trials,
        )
        self.trials.append(summary)
        if not result.complete:
            self.machine.safe_stop(f"{result.abort_kind}: {result.abort_detail}")
            self._emit(StateChanged(State.SAFE_STOP, result.abort_kind or ""))
        self._emit(TrialEnded(summary))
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
            self._emit(StateChanged(State.SAFE_STOP, "estop"))

    def rearm(self, who: str = "therapist") -> None:
        """The therapist's explicit re-arm after a safe stop. Reconnects a reset device; zeroes
        the rest pose again when an IMU joint lost its zero (a device restart)."""
        self._recover_devices()
        imu_joints = getattr(self.rig, "imu_joints", None)
        if imu_joints is not None and any(not s.zeroed for _, s in imu_joints()):
            self.zero_rest_pose()  # an MTi restarted (ImuReset): its zero no longer holds
        self.machine.rearm()
        self.recorder.event("note", {"detail": f"re-armed by {who}"})
        self._emit(StateChanged(State.READY, "rearm"))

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
        self._emit(StateChanged(self.state, "ended"))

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
    def _bank_offsets(self) -> list[int]:
        """Joint j's first candidate's session-wide index (the banks one after the other)."""
        sizes = [len(e.bank) for e in self.engine.engines]
        return [sum(sizes[:j]) for j in range(len(sizes))]

    def _recover_devices(self) -> None:
        channels = [c.channel for c in self.map.channels]
        self.rig.recover_devices(channels, self.settings.frequency_hz)


def _is_check(planned: Any) -> bool:
    """Whether the update before planned this trial as a check trial (for any joint)."""
    updates = [planned, *(getattr(planned, "joints", None) or ())] if planned is not None else []
    return any(bool(getattr(getattr(u, "clinical", None), "next_check", False)) for u in updates)
