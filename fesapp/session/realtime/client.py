"""The application's side of the real-time process: a rig whose devices live in that process.

`RemoteRig` is a `rigs.rig.Rig` (clock, stimulator, sensor, description, `run_trial`), so the
runner, the TUI and the headless command keep their API. Its operations travel as the typed
requests of `protocol` (`RtProcess.ask`); a trial's plan goes over as one `RunTrial`
(`RtProcess.start_trial`), which returns a handle with `request_stop` and `live`, the two
things other threads ask of a running loop, and comes back as one `TrialDone`. A heartbeat
thread tells the process the application is alive; a reader thread hands answers to whoever
waits for them.

If the process is lost during a trial, the trial is returned aborted (never complete) with the
samples it wrote into the live table; the application's guard (`guard`) has stopped
stimulation, or, without a line to the device, the device's own watchdog.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing as mp
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers.base import AngleSample, AngleSensor, ChannelStimulation, MonotonicClock, Stimulator
from drivers.errors import StimulatorFault
from fesapp.session.realtime import worker as rt_worker
from fesapp.session.realtime.child_start import usable_std_streams
from fesapp.session.realtime.guard import StopGuard
from fesapp.session.realtime.live_table import SIZE, LiveTable, empty_signals
from fesapp.session.realtime.protocol import (
    HEARTBEAT_S,
    Configure,
    Connect,
    DeviceIdentities,
    EStop,
    Heartbeat,
    ImuJoints,
    LatestAngle,
    Operation,
    Ready,
    RecoverDevices,
    RemoteError,
    Reply,
    Request,
    RigSpec,
    RunTrial,
    Service,
    Shutdown,
    StartSensor,
    StartWorld,
    Stop,
    TrialDone,
    Update,
    ZeroRestPose,
)

if TYPE_CHECKING:
    from fesapp.session.faults import FaultPlan, FaultSpec
    from fesapp.session.rigs.rig import OnRunning
    from fesapp.session.trial.loop import TrialResult
    from fesapp.session.trial.plan import TrialPlan

log = logging.getLogger("fesapp.session.rt")
START_TIMEOUT_S = 60.0  # spawn + imports + opening the devices, on a loaded machine
CALL_TIMEOUT_S = 10.0
LOSS_WAIT_S = 1.0  # for the guard's account of a lost process
RESULT_MARGIN_S = 30.0  # beyond the trial's own length, before the process counts as lost


class RealtimeProcessLost(StimulatorFault):
    """The real-time process ended or stopped answering."""

    kind = "realtime-process"
    abort_kind = "realtime-process-fault"


class RemoteDeviceFault(StimulatorFault):
    """A device fault of the real-time process that could not cross as its own type;
    `type_name` is that type's name and `message` its text; `kind` and `abort_kind` are its
    class's (drivers.errors), so the session treats it as the fault itself."""

    type_name: str = ""
    message: str = ""


class _Waiter:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.message: Any = None

    def set(self, message: Any) -> None:
        self.message = message
        self.event.set()


class RtProcess:
    """The spawned real-time process and its command channel."""

    def __init__(self, spec: RigSpec) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        line_conn, line_child = ctx.Pipe(duplex=True)  # a Unix socket: the port's descriptor
        self._live_raw = ctx.RawArray("d", SIZE)
        self.live_table = LiveTable(self._live_raw)
        self.process = ctx.Process(
            target=rt_worker.main,
            args=(child, self._live_raw, spec, line_child),
            name="fesapp-rt",
            daemon=True,
        )
        with usable_std_streams():  # a UI's print capture has no descriptor to pass on
            self.process.start()
        child.close()  # only the process holds its end: its death ends our reads
        line_child.close()
        self.guard = StopGuard(self.process, self.live_table.cells, line_conn)
        self.device = spec.device
        self._send_lock = threading.Lock()
        self._waiters: dict[int, _Waiter] = {}
        self._waiters_lock = threading.Lock()
        self._seq = itertools.count(1)
        self._closed = threading.Event()
        self._lost: str | None = None
        self._closing = False
        if not self._conn.poll(START_TIMEOUT_S):
            self.process.kill()
            raise RealtimeProcessLost("the real-time process did not start in time")
        first = self._conn.recv()
        if isinstance(first, Reply) and first.error is not None:
            self.process.join(5.0)
            raise _as_exception(first.error)
        assert isinstance(first, Ready)
        self.ready: Ready = first
        self.guard.on_loss = self._on_loss
        self.guard.start()  # the port's descriptor (if any) was sent before Ready
        threading.Thread(target=self._read, name="fesapp-rt-reader", daemon=True).start()
        threading.Thread(target=self._beat, name="fesapp-rt-heartbeat", daemon=True).start()

    # --- channel ----------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        if self._lost is not None:
            raise RealtimeProcessLost(self._lost)
        try:
            with self._send_lock:
                self._conn.send(msg)
        except (OSError, EOFError, ValueError) as exc:
            raise RealtimeProcessLost(f"the real-time process is gone ({exc})") from None

    def _expect(self, seq: int) -> _Waiter:
        waiter = _Waiter()
        with self._waiters_lock:
            self._waiters[seq] = waiter
        return waiter

    def _wait(self, seq: int, waiter: _Waiter, timeout: float | None) -> Any:
        if not waiter.event.wait(timeout):
            with self._waiters_lock:
                self._waiters.pop(seq, None)
            raise RealtimeProcessLost(f"no answer from the real-time process in {timeout:g} s")
        return waiter.message

    def ask(self, operation: Operation, timeout: float = CALL_TIMEOUT_S) -> Any:
        """One operation of the protocol, answered by the process: its value, or its error
        raised here."""
        seq = next(self._seq)
        waiter = self._expect(seq)
        self.send(Request(seq, operation))
        reply = self._wait(seq, waiter, timeout)
        if reply.error is not None:
            raise _as_exception(reply.error)
        return reply.value

    def estop(self, kind: str = "estop", detail: str = "e-stop pressed") -> None:
        """To the process's listener at once (not queued behind a trial)."""
        self.send(EStop(kind, detail, time.monotonic()))

    def start_trial(self, plan: TrialPlan, faults: tuple[FaultSpec, ...] = ()) -> TrialHandle:
        seq = next(self._seq)
        waiter = self._expect(seq)
        self.send(RunTrial(seq, plan, faults))
        return TrialHandle(self, seq, waiter)

    def _read(self) -> None:
        while True:
            try:
                msg = self._conn.recv()
            except (EOFError, OSError):
                break
            with self._waiters_lock:
                waiter = self._waiters.pop(getattr(msg, "seq", -1), None)
            if waiter is not None:
                waiter.set(msg)
        self._lost = "the real-time process ended"
        if not self._closing:
            log.error("the real-time process ended unexpectedly")
        with self._waiters_lock:
            waiters, self._waiters = list(self._waiters.values()), {}
        for waiter in waiters:
            waiter.set(None)

    def _beat(self) -> None:
        while not self._closed.wait(HEARTBEAT_S):
            try:
                self.send(Heartbeat())
            except RealtimeProcessLost:
                return

    def _on_loss(self, loss: Any) -> None:
        """The guard found the process ended or frozen (and ended it): nothing more goes to it."""
        if self._lost is None:
            self._lost = loss.sentence()

    def guard_account(self) -> str:
        """Who stops (or stopped) the device now that this process cannot."""
        loss = self.guard.loss
        if loss is not None:
            return loss.sentence()
        if self.guard.has_line:
            return "the application stops the stimulator on its own line"
        return "the stimulator's own watchdog stops it (RehaStim2 1.2 s, P24 2 s)"

    def pause_heartbeat(self) -> None:
        """Tests: the application stops talking (as if hung)."""
        self._closed.set()

    # --- live table -------------------------------------------------------------------------
    def live(self, seq: int) -> dict[str, np.ndarray] | None:
        return self.live_table.read(seq)

    # --- end --------------------------------------------------------------------------------
    def close(self, timeout: float = 5.0) -> None:
        if self.process.pid is None:
            return
        self._closing = True
        self.guard.quit()  # an orderly end: the process stops the device itself
        if self._lost is None and self.process.is_alive():
            seq = next(self._seq)
            waiter = self._expect(seq)
            try:
                self.send(Shutdown(seq))
                self._wait(seq, waiter, timeout)
            except RealtimeProcessLost as exc:
                log.warning("real-time process shutdown: %s", exc)
        self._closed.set()
        self.process.join(timeout)
        if self.process.is_alive():  # SIGTERM: an e-stop, then exit
            self.process.terminate()
            self.process.join(2.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(1.0)
        self._conn.close()
        self.guard.close()


class TrialHandle:
    """A trial running in the real-time process: what the runner keeps as its `_loop`."""

    def __init__(self, rt: RtProcess, seq: int, waiter: _Waiter) -> None:
        self.rt, self.seq, self._waiter = rt, seq, waiter

    def request_stop(self, kind: str = "estop", detail: str = "e-stop pressed") -> None:
        try:
            self.rt.estop(kind, detail)
        except RealtimeProcessLost as exc:  # nothing left to tell: the guard stops the device
            log.error("e-stop: %s; %s", exc, self.rt.guard_account())

    def live(self) -> dict[str, np.ndarray] | None:
        """The trial's signals so far; None until its first sample, as the in-process loop's
        before it runs (the table is begun after the reset interval and the settling: a view
        that reshaped the empty (0, joints) arrays failed there, the TUI's live plots 1 in 7
        multi-joint sessions on the real clock)."""
        live = self.rt.live(self.seq)
        return None if live is None or not len(live["time"]) else live

    def wait(self, timeout: float) -> TrialDone:
        msg = self._waiter.event.wait(timeout) and self._waiter.message
        if not isinstance(msg, TrialDone):
            if not msg:  # timed out or the process died: make sure nothing stimulates
                with contextlib.suppress(RealtimeProcessLost):
                    self.rt.estop("realtime-process", "the real-time process stopped answering")
            raise RealtimeProcessLost(self.rt._lost or f"no trial result in {timeout:g} s")
        if msg.error is not None:
            raise _as_exception(msg.error)
        return msg


class RemoteRig:
    """A `rigs.rig.Rig` whose devices are opened and driven by the real-time process."""

    simulated = False

    def __init__(self, spec: RigSpec) -> None:
        self.rt = RtProcess(spec)
        self.clock = MonotonicClock()  # CLOCK_MONOTONIC: the same time line in both processes
        self.kind = spec.kind
        ready = self.rt.ready
        self.description = dict(ready.description) | {
            "realtime_process": {"pid": ready.pid, "notice": ready.notice, "grant": ready.grant}
        }
        self.notice = ready.notice
        self.stimulator = RemoteStimulator(self.rt)
        self.sensor = RemoteSensor(self.rt)
        self.emulator = self.encoder_emulator = self.arm = self.patient = self.arm_plant = None

    def begin_movement(self, trial: int, rest: bool = False) -> None:
        """Done by the process at the start of each trial (TrialPlan.movement_trial)."""

    def start_world(self, period_s: float) -> None:
        self.rt.ask(StartWorld(period_s))

    def world_tick(self, now: float, *, move_arm: bool = True) -> None:
        """Only simulated rigs are ticked from outside; this one runs on the real clock."""

    def run_trial(
        self, plan: TrialPlan, faults: FaultPlan | None, on_running: OnRunning
    ) -> TrialResult:
        """The plan goes over as one RunTrial with this trial's faults; the finished trial
        comes back as one TrialDone, and the plan's own state after the trial (a ramp's
        findings) is copied back into the caller's stepper, in place (`adopt_state`)."""
        specs = (
            ()
            if faults is None or plan.trial_index is None
            else tuple(s for s in faults.specs if s.trial == plan.trial_index)
        )
        started = self.clock.now()
        seq = None
        try:
            handle = self.rt.start_trial(plan, specs)
            seq = handle.seq
            on_running(handle)
            try:
                done = handle.wait(plan.N * plan.period_s + RESULT_MARGIN_S)
            finally:
                on_running(None)
        except RealtimeProcessLost as exc:
            log.error("trial lost with the real-time process: %s", exc)
            return lost_trial(
                self.rt, seq, started, len(plan.stimulation_map.channels), str(exc)
            )
        if faults is not None:
            faults.fired.extend(s for s in specs if s not in faults.fired)
        if plan.stepper is not None and done.stepper is not None:
            adopt_state(plan.stepper, done.stepper)
        assert done.result is not None  # a TrialDone without a result carries its error
        return done.result

    def imu_joints(self) -> list[tuple[str, ImuJointState]]:
        """(joint, its state: `zeroed`) of every IMU joint, as the process's sensors say now."""
        return [(j, ImuJointState(z)) for j, z in self.rt.ask(ImuJoints())]

    def zero_rest_pose(self, duration_s: float, period_s: float) -> list[tuple[str, Any]]:
        """The IMU joints' rest-pose zeroing, done in the process where their drivers are
        (`LocalRig.zero_rest_pose`): (joint, RestPose) per IMU joint; its RestPoseError or
        sensor fault raised here."""
        from fesapp.session.rigs.local import MEASURING_WAIT_S

        timeout = duration_s + MEASURING_WAIT_S + CALL_TIMEOUT_S
        return self.rt.ask(ZeroRestPose(duration_s, period_s), timeout=timeout)

    def device_identities(self) -> dict[str, Any]:
        return self.rt.ask(DeviceIdentities())

    def recover_devices(self, channels: list[int], frequency_hz: float) -> None:
        self.rt.ask(RecoverDevices(tuple(channels), frequency_hz), timeout=30.0)

    def close(self) -> None:
        self.rt.close()


class ImuJointState:
    """An IMU joint of the process as the runner asks after it: zeroed or not."""

    def __init__(self, zeroed: bool) -> None:
        self.zeroed = zeroed


class RemoteStimulator(Stimulator):
    def __init__(self, rt: RtProcess) -> None:
        self.rt = rt

    def connect(self, timeout: float = 2.0) -> None:
        self.rt.ask(Connect(timeout), timeout=timeout + CALL_TIMEOUT_S)

    def configure(self, channels: Sequence[int], frequency_hz: float) -> None:
        self.rt.ask(Configure(tuple(channels), frequency_hz))

    def update(self, stimulation: Sequence[ChannelStimulation]) -> None:
        self.rt.ask(Update(tuple(stimulation)))

    def stop(self) -> None:
        self.rt.ask(Stop())

    def emergency_stop(self) -> object:
        self.rt.estop("estop", "e-stop between trials")
        return None

    def service(self, now: float | None = None) -> None:
        self.rt.ask(Service())

    def close(self) -> None:
        """Closed by the process at shutdown (RemoteRig.close)."""


class RemoteSensor(AngleSensor):
    def __init__(self, rt: RtProcess) -> None:
        self.rt = rt

    def start(self, period_s: float) -> None:
        self.rt.ask(StartSensor(period_s))

    def latest(self) -> AngleSample | None:
        return self.rt.ask(LatestAngle())

    def close(self) -> None:
        """Closed by the process at shutdown (RemoteRig.close)."""


def lost_trial(rt: RtProcess, seq: int | None, started_at: float, channels: int,
               detail: str) -> TrialResult:  # fmt: skip
    """The trial as the application knows it when the real-time process is gone: aborted,
    with the samples the process wrote into the live table (shared memory, which outlives it)
    and the guard's account of who stopped stimulation when (issue 22)."""
    from fesapp.session.trial.loop import TrialResult

    rt.guard.done.wait(LOSS_WAIT_S)  # it acts within FREEZE_TRIAL_S + the stop's answer
    loss = rt.guard.loss
    live = rt.live(seq) if seq is not None else None
    now = time.monotonic()
    if live is None:
        live = empty_signals(channels)
    stop_at = None if loss is None or loss.stop is None else loss.stop.written_at
    if loss is not None:
        detail = loss.sentence()
    return TrialResult(
        "aborted",
        "realtime-process",
        detail,
        live["time"],
        live["angle"],
        live["reference"],
        live["requested_input"],
        live["applied_input"],
        live["pulse_us"],
        live["current_mA"],
        [],
        started_at,
        now,
        stop_at,
        None if loss is None else loss.detected_at,
        missing=np.isnan(live["angle"]).any(axis=1),  # the loop wrote missed samples as NaN
        period_s=float(np.median(np.diff(live["time"]))) if len(live["time"]) > 1 else 0.0,
    )


def adopt_state(local: Any, remote: Any, _seen: set[int] | None = None) -> None:
    """Copy `remote`'s state (the unpickled copy of `local` after its trial in the process)
    into `local`, keeping every object `local` holds: a multi-joint ramp's stepper wraps the
    RampStepper its CalibrationRamp reads the findings from (trial.ramp.OneChannel), and a
    shallow copy of the wrapper left that one untouched (measured: every ramp through the
    process reported 'reached 0.0 deg'). Objects of the same type are updated attribute by
    attribute, lists of the same length element by element; anything else is replaced."""
    seen = set() if _seen is None else _seen
    if id(local) in seen:
        return
    seen.add(id(local))
    for name, value in vars(remote).items():
        mine = vars(local).get(name)
        if _same_object_kind(mine, value):
            adopt_state(mine, value, seen)
        elif isinstance(mine, list) and isinstance(value, list) and len(mine) == len(value):
            for i, (a, b) in enumerate(zip(mine, value, strict=True)):
                if _same_object_kind(a, b):
                    adopt_state(a, b, seen)
                else:
                    mine[i] = b
        else:
            vars(local)[name] = value  # also a frozen dataclass's field, as unpickling sets it


def _same_object_kind(a: Any, b: Any) -> bool:
    """Both plain objects of one class (attributes in a __dict__): adopted in place."""
    return (
        a is not None
        and type(a) is type(b)
        and hasattr(a, "__dict__")
        and not isinstance(a, type | np.ndarray)
    )


def _as_exception(error: BaseException) -> BaseException:
    if isinstance(error, RemoteError) and error.extra.get("device_fault"):
        fault = RemoteDeviceFault(str(error))
        fault.kind, fault.type_name, fault.message = error.kind, error.type_name, error.message
        fault.abort_kind = error.extra.get("abort_kind") or f"{error.kind}-fault"
        return fault
    return error
