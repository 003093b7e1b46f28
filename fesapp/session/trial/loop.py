"""The real-time trial loop: one trial, one sample per control period, on its own thread.

Each sample: read the latest angle, let the supervisor check it, run the controller's sample
step, map the input to pulse widths, clamp them to the limits, send the update, and tell the
controller what was actually applied. Any problem ends the trial in the safe state within the
same period: the stop frame is written first, everything else (acks, logging) after.

Sample t is the schedule's deadline t, time t T: a deadline the loop missed (a stall of the
host) is a missing sample (`TrialResult.missing`: angle NaN, the input the stimulator kept
delivering), never a shift of the later samples, and the trial ends after N samples of time
(see trial.missing).

An e-stop from another thread (`request_stop`) writes the stop frame from that thread at once,
without waiting for the loop's next sample.
"""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from drivers.base import AngleSensor, Stimulator
from drivers.errors import DeviceFault
from fesapp.control.noilc import TrialStepper
from fesapp.session.safety.stimmap import StimulationMap
from fesapp.session.safety.supervisor import ClipRecord, SafetyStop, SafetySupervisor
from fesapp.session.trial.schedule import PeriodicSchedule


@dataclass
class TrialResult:
    """What one trial did, sample by sample up to its end or its fault."""

    status: str  # "complete" | "aborted"
    abort_kind: str | None
    abort_detail: str | None
    time: np.ndarray  # sample times [s] on the session clock
    angle: np.ndarray  # (n, channels) [rad]
    reference: np.ndarray  # (n, channels)
    u_requested: np.ndarray  # what the controller asked for
    u_applied: np.ndarray  # what the muscle got (after map, limits, quantisation)
    pulse_us: np.ndarray  # (n, channels) int
    current_mA: np.ndarray  # (n, channels) int
    clips: list[ClipRecord]
    started_at: float
    ended_at: float
    stop_written_at: float | None = None  # when the stop frame went on the wire (fault paths)
    fault_at: float | None = None
    compute_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # control, no device IO
    overruns: int = 0
    io_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # sensor read + stim update
    lateness_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # wake-up - deadline
    compute_cpu_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # its CPU time
    # (n,) bool: deadlines the loop missed (angle NaN, input held as the device kept it)
    missing: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    period_s: float = 0.0

    @property
    def missing_samples(self) -> int:
        return int(np.count_nonzero(self.missing))

    @property
    def samples(self) -> int:
        return len(self.time)

    @property
    def complete(self) -> bool:
        return self.status == "complete"


class TrialLoop:
    def __init__(
        self,
        stimulator: Stimulator,
        sensor: AngleSensor,
        supervisor: SafetySupervisor,
        stimulation_map: StimulationMap,
        schedule: PeriodicSchedule,
        N: int,
        session_start: float,
        joint: int | None = None,
    ) -> None:
        self.stim, self.sensor, self.supervisor = stimulator, sensor, supervisor
        # a multi-joint rig's one joint this run ramps; every joint's angle is checked and
        # recorded (the others' motion during it calibrates the coupling), and the ramp's
        # stepper picks its own (trial.ramp.OneChannel)
        self.joint = joint
        self.map, self.schedule, self.N = stimulation_map, schedule, N
        self.session_start = session_start
        self._stop = threading.Event()
        self._stop_lock = threading.Lock()
        self._stop_reason: tuple[str, str] | None = None
        self._stop_written_at: float | None = None
        self.fault_injector = None  # tests: callable(sample) run before each sample
        # callable(t, time, angle, reference, applied, pulse, requested, current) after each
        # sample: must not block (the real-time process writes the row into shared memory for
        # live views and for the record of a trial it cannot finish)
        self.on_sample = None
        self._live: tuple | None = None  # (samples so far, arrays) for live views

    # --- from any thread --------------------------------------------------------------------
    def request_stop(self, kind: str = "estop", detail: str = "e-stop pressed") -> None:
        """Stop now: the stop frame is written from the calling thread, then the loop ends the
        trial at its next sample. The flag is set before the stop frame is written and the
        loop's update checks it under the driver's write lock (`update_unless`), so no update
        can reach the wire after this stop frame, even from a sample already in progress."""
        with self._stop_lock:
            if self._stop_reason is None:
                self._stop_reason = (kind, detail)
            self._stop.set()
            self._write_stop()

    def _write_stop(self) -> None:
        with contextlib.suppress(DeviceFault):  # link dead: the device's watchdog stops it
            self.stim.emergency_stop()
        if self._stop_written_at is None:
            self._stop_written_at = self.schedule.clock.now()

    def live(self) -> dict[str, np.ndarray] | None:
        """A copy of the running trial's signals so far (for live plots; any thread)."""
        live = self._live
        if live is None:
            return None
        n, t_arr, angle, ref, u_app, pw = live
        return {
            "time": t_arr[:n].copy(),
            "angle": angle[:n].copy(),
            "reference": ref[:n].copy(),
            "applied_input": u_app[:n].copy(),
            "pulse_us": pw[:n].copy(),
        }

    # --- the loop -------------------------------------------------------------------------
    def run(
        self, stepper: TrialStepper | None, reference: np.ndarray, stimulate: bool = True
    ) -> TrialResult:
        """Run one trial of N samples. `stepper` None (or stimulate False): voluntary only."""
        N, m = self.N, len(self.map.channels)
        sup, clock = self.supervisor, self.schedule.clock
        t_arr = np.zeros(N)
        angle = np.zeros((N, m))
        u_req = np.zeros((N, m))
        u_app = np.zeros((N, m))
        pw_arr = np.zeros((N, m), dtype=np.int64)
        cur_arr = np.zeros((N, m), dtype=np.int64)
        compute = np.zeros(N)
        io = np.zeros(N)
        cpu = np.zeros(N)
        late0 = len(self.schedule.lateness)
        started = clock.now()
        self.schedule.restart(started)  # sample t is deadline t
        missing = np.zeros(N, dtype=bool)
        self._live = (0, t_arr, angle, np.asarray(reference), u_app, pw_arr)
        sup.begin_trial(started)
        overruns0 = self.schedule.overruns
        status, kind, detail, fault_at = "complete", None, None, None
        n = 0
        sending = False
        arrays = (t_arr, angle, u_req, u_app, pw_arr, cur_arr)
        try:
            if stimulate:
                self.stim.arm()  # a stopped driver refuses updates until the trial re-arms it
            t, injected, y = 0, -1, 0.0  # y: the last measured angle (set at sample 0)
            while t < N:
                if self._stop.is_set():
                    raise SafetyStop(*self._stop_reason)  # type: ignore[misc]
                if self.fault_injector is not None:
                    for j in range(injected + 1, t + 1):  # a fault due in a missed sample too
                        self.fault_injector(j)
                    injected = t
                now = clock.now()
                if t and (k := self.schedule.catch_up(now)) > t:  # stalled since waking
                    n = self._missed(t - 1, min(k, N), stepper, y, started, missing, arrays)
                    if k >= N:
                        break
                    t = k
                c0, p0 = time.perf_counter(), time.thread_time()
                sample = self.sensor.latest()
                io[t] = time.perf_counter() - c0
                io_cpu = time.thread_time() - p0
                y = sup.check_sensor(now, sample)
                sup.check_time(now, self.session_start)
                try:
                    u = stepper.input(t) if (stepper is not None and stimulate) else np.zeros(m)
                    pw_req = self.map.pulse_widths(u)
                except SafetyStop:
                    raise
                except Exception as exc:  # any controller error is a fault
                    raise SafetyStop(
                        "controller-exception", f"{type(exc).__name__}: {exc}"
                    ) from exc
                pw = sup.clamp(t, pw_req) if stimulate else np.zeros(m, dtype=np.int64)
                command = self.map.stimulation(pw)
                if pw.any() or sending:
                    c1, p1 = time.perf_counter(), time.thread_time()
                    if not self.stim.update_unless(command, self._stop.is_set):
                        raise SafetyStop(*self._stop_reason)  # type: ignore[misc]
                    io[t] += time.perf_counter() - c1
                    io_cpu += time.thread_time() - p1
                    sending = bool(pw.any())
                applied = self.map.applied_input(_in_force(self.stim, self.map, pw))
                if stepper is not None:
                    try:
                        stepper.update(t, applied, _per_channel(y, m))
                    except Exception as exc:
                        raise SafetyStop(
                            "controller-exception", f"{type(exc).__name__}: {exc}"
                        ) from exc
                compute[t] = time.perf_counter() - c0 - io[t]
                cpu[t] = time.thread_time() - p0 - io_cpu  # this thread's CPU, device calls out
                t_arr[t], angle[t], u_req[t], u_app[t] = now - started, y, u, applied
                pw_arr[t] = pw
                cur_arr[t] = [c.current_mA for c in command]
                n = t + 1
                self._live = (n, *self._live[1:])  # type: ignore[index]
                if self.on_sample is not None:
                    self.on_sample(t, t_arr[t], y, self._live[3][t], applied, pw, u, cur_arr[t])
                if self.schedule.simulated:
                    self.stim.service(now)
                if getattr(stepper, "done", False):
                    break  # a calibration ramp that reached its goal
                if t == N - 1:
                    break
                k, _ = self.schedule.next_sample()
                if k > t + 1:  # deadlines t+1 .. k-1 were missed: missing samples, no shift
                    n = self._missed(t, min(k, N), stepper, y, started, missing, arrays)
                t = k
            self.stim.stop()  # end of the movement: stimulation off, acknowledged
        except SafetyStop as stop:
            status, kind, detail = "aborted", stop.kind, stop.detail
        except DeviceFault as fault:
            fault = _root_cause(self.stim, fault, started)
            status, kind, detail = "aborted", _fault_kind(fault), str(fault)
            if self._stop_reason is not None:  # the e-stop came first; the driver then refused
                kind, detail = self._stop_reason
        except Exception as exc:  # the loop never dies with stimulation on
            status, kind, detail = "aborted", "loop-exception", f"{type(exc).__name__}: {exc}"
        if status == "aborted":
            fault_at = clock.now()
            with self._stop_lock:
                self._write_stop()
            with contextlib.suppress(DeviceFault):  # the link may be dead: the device's
                self.stim.stop()  # watchdog then stops it within 1.2 s
        return TrialResult(
            status,
            kind,
            detail,
            t_arr[:n],
            angle[:n],
            np.asarray(reference)[:n],
            u_req[:n],
            u_app[:n],
            pw_arr[:n],
            cur_arr[:n],
            list(sup.clips.values()),
            started,
            clock.now(),
            self._stop_written_at if status == "aborted" else None,
            fault_at,
            compute[:n],
            self.schedule.overruns - overruns0,
            io[:n],
            np.array(self.schedule.lateness[late0:]),
            cpu[:n],
            missing[:n],
            self.schedule.period,
        )

    def _missed(self, t, end, stepper, y, started, missing, arrays) -> int:
        """Samples t+1 .. end-1 were missed (the loop woke for deadline `end` or later): their
        angle is unknown (NaN); the stimulator kept delivering sample t's pulse widths, so that
        is their input, applied and requested; the controller's stepper steps through them with
        that input (without a measurement, where it can). Returns the samples so far."""
        t_arr, angle, u_req, u_app, pw_arr, cur_arr = arrays
        for j in range(t + 1, end):
            t_arr[j] = self.schedule.deadline(j) - started
            angle[j] = np.nan
            u_req[j], u_app[j] = u_app[t], u_app[t]
            pw_arr[j], cur_arr[j] = pw_arr[t], cur_arr[t]
            missing[j] = True
            if stepper is not None:
                try:
                    skip = getattr(stepper, "missed", None)
                    if skip is not None:
                        skip(j, u_app[t])
                    else:  # the last measured angle, held
                        stepper.update(j, u_app[t], _per_channel(y, len(u_app[t])))
                except Exception as exc:
                    raise SafetyStop(
                        "controller-exception", f"{type(exc).__name__}: {exc}"
                    ) from exc
            self._live = (j + 1, *self._live[1:])  # type: ignore[index]
            if self.on_sample is not None:
                self.on_sample(
                    j, t_arr[j], angle[j], self._live[3][j], u_app[j], pw_arr[j], u_req[j],
                    cur_arr[j],
                )  # fmt: skip
        return end


def _per_channel(y: float | np.ndarray, m: int) -> np.ndarray:
    """The measured angle per channel: one joint's for every channel, or (a multi-joint rig,
    channel j driving joint j) each joint's own."""
    return np.broadcast_to(np.asarray(y, dtype=float), (m,)).copy()


def _in_force(stim: Stimulator, smap: StimulationMap, sent: np.ndarray) -> np.ndarray:
    """The pulse widths the device has in force (what the muscle gets), where the driver can
    tell; else what was sent."""
    delivered = stim.delivered()
    if delivered is None:
        return sent
    by_channel = {d.channel: d.pulse_width_us for d in delivered}
    return np.array([by_channel.get(c.channel, 0) for c in smap.channels], dtype=np.int64)


def _root_cause(stim: Stimulator, fault: DeviceFault, since: float) -> DeviceFault:
    """The first device fault of this trial: a StimulationError is followed by 'wrong mode'
    refusals of the updates after it, and the therapist needs to see the cause."""
    history = getattr(stim, "faults", None) or []
    this_trial = [f for f in history if (getattr(f, "time", None) or since) >= since]
    return this_trial[0] if this_trial else fault


def _fault_kind(fault: DeviceFault) -> str:
    """How the trial ended, by the fault's class (drivers.errors: each class names its abort
    kind; a fault of the real-time process crosses with its kind, realtime.client)."""
    return fault.abort_kind
