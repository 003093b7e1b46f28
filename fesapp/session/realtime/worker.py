"""The real-time process: it owns the devices (serial port, CAN bus) and runs the trial loop.

Started by the application (`fesapp.session.realtime.client`) with multiprocessing's spawn. Its main
thread executes commands one at a time (device calls, trials); a listener thread reads the
command channel all the time, so an e-stop reaches the running loop within a fraction of a
period and is never queued behind a trial. The listener is also the heartbeat watchdog: when the
application dies (the channel ends) or says nothing for HEARTBEAT_TIMEOUT_S, the process stops
stimulation by itself; when the application is gone it then closes the devices and exits.
The other way round (issue 22): each time the stimulator's port is opened its descriptor is
handed to the application, and the listener and the loop write their signs of life into the
live table; the application's guard (realtime.guard) stops the device itself when this process dies
or freezes.

During a trial the garbage collector is frozen and disabled (collected before, in the reset
interval); the process asks for real-time scheduling and locked memory (priority) and reports
what it got. Ctrl-C in the terminal reaches the whole process group: the process ignores SIGINT
(the application decides), and SIGTERM is an e-stop followed by an orderly exit.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import pickle
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from drivers.errors import DeviceFault
from fesapp.session.realtime.live_table import LiveTable
from fesapp.session.realtime.probe import probe_enabled
from fesapp.session.realtime.protocol import (
    BEAT_POLL_S,
    HEARTBEAT_TIMEOUT_S,
    LISTEN_POLL_S,
    ArmAngles,
    Configure,
    Connect,
    DeviceIdentities,
    EStop,
    Heartbeat,
    ImuJoints,
    LatestAngle,
    ProbeReport,
    ProtocolError,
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
    Stimulating,
    StimulatorFigures,
    Stop,
    TrialDone,
    Update,
    UpdatesSent,
    Wire,
    ZeroRestPose,
)

if TYPE_CHECKING:
    from fesapp.session.rigs.local import LocalRig

SWITCH_INTERVAL_S = 0.0005  # GIL hand-over between the loop and the driver threads
PROBE_LIST_MAX = 100  # long periods listed one by one in the bench's JSON


def main(conn: Any, live_raw: Any, spec: RigSpec, line_conn: Any = None) -> None:
    """The process's entry point (spawned). `line_conn`: where the stimulator port's
    descriptor goes to the application's second stop path (realtime.guard.StopGuard)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _keep_off_the_terminal()
    Worker(conn, live_raw, spec, line_conn).serve()


def _keep_off_the_terminal() -> None:
    """On a terminal (the TUI) this process's messages would be drawn over the screen: they go
    to a log file instead (named in the session's record). Pipes and files are kept."""
    if not os.isatty(2):
        return
    import tempfile

    path = os.path.join(tempfile.gettempdir(), f"fesapp-rt-{os.getpid()}.log")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.environ["FESAPP_RT_LOG"] = path


class Worker:
    def __init__(self, conn: Any, live_raw: Any, spec: RigSpec, line_conn: Any = None) -> None:
        self.conn, self.spec, self.line_conn = conn, spec, line_conn
        self.live = LiveTable(live_raw)
        self.live.beat()
        self._line_key: tuple | None = None  # the stimulator port last handed over
        self.rig: LocalRig | None = None  # a WorldRig for the mock world
        self._send_lock = threading.Lock()
        self._queue: queue.Queue = queue.Queue()
        self._loop_lock = threading.Lock()
        self._loop: Any = None
        self._estop_pending: tuple[str, str] | None = None
        self._last_heard = time.monotonic()
        self._silence_reported = False
        self.stops: list[tuple[str, float]] = []  # (why, when) of every stop this process made
        self._probe_on = probe_enabled()  # `fesapp bench realtime` only: see realtime.probe
        self._long_periods: list[dict[str, Any]] = []
        self._phases: list[dict[str, Any]] = []  # each trial's phase figures (probe only)
        self._census: dict[str, Any] = {}
        self._grant: dict[str, Any] = {"policy": "SCHED_OTHER"}
        self._top: set[int] = set()

    # --- main thread ------------------------------------------------------------------------
    def serve(self) -> None:
        from fesapp.session.realtime.priority import (
            boost_this_thread,
            grant_priority,
            not_asked,
            notice,
            place_threads,
        )

        grant = grant_priority() if self.spec.priority else not_asked()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:
            self.rig = _open_rig(self.spec)
        except BaseException as exc:
            self._send(Reply(0, error=_portable(exc)))
            return
        boost_this_thread(grant)  # the loop's level; every other Python thread just below it
        signal.signal(signal.SIGTERM, lambda *_: self._on_term())
        description = dict(self.rig.description)
        if os.environ.get("FESAPP_RT_LOG"):
            description["realtime_log"] = os.environ["FESAPP_RT_LOG"]
        self._publish_line()  # before Ready: the application receives it first
        self.live.beat()  # the guard starts watching at Ready
        self._send(Ready(notice(grant), grant, description, os.getpid()))
        listener = threading.Thread(target=self._listen, name="fesapp-rt-listener", daemon=True)
        listener.start()
        self._grant, self._top = grant, {threading.get_native_id(), listener.native_id}
        place_threads(grant, self._top)  # the device threads _open_rig started
        try:
            while True:
                msg = self._queue.get()
                if msg is None:  # the application is gone: stimulation was stopped already
                    break
                if isinstance(msg, Shutdown):
                    self._close_rig()
                    self._send(Reply(msg.seq))
                    return
                if isinstance(msg, RunTrial):
                    self._send(self._run_trial(msg))
                elif isinstance(msg, Request):
                    reply = self._answer(msg)
                    self._publish_line()  # a connect or a recovery may have opened the port
                    self._send(reply)
                else:
                    self._refuse(msg)
        finally:
            self._close_rig()

    def _answer(self, msg: Request) -> Reply:
        """One operation, dispatched by its type (HANDLERS); any other is refused."""
        handler = HANDLERS.get(type(msg.operation))
        if handler is None:
            error = ProtocolError(
                f"the real-time process has no operation {type(msg.operation).__name__!r}"
            )
            return Reply(msg.seq, error=error)
        try:
            return Reply(msg.seq, handler(self, msg.operation))
        except BaseException as exc:
            return Reply(msg.seq, error=_portable(exc))

    def _refuse(self, msg: Any) -> None:
        """A message not of the protocol: answered with an error when it names a seq."""
        error = ProtocolError(f"the real-time process has no message {type(msg).__name__!r}")
        print(f"fesapp real-time process: {error}", file=sys.stderr)
        seq = getattr(msg, "seq", None)
        if isinstance(seq, int):
            self._send(Reply(seq, error=error))

    def _publish_line(self) -> None:
        """Hand the application a duplicate of the stimulator port's descriptor, each time a
        port is (re)opened: its way to stop the device when this process cannot (issue 22).
        Only a port with an OS descriptor (a serial device, a pty) has one; it never writes on
        it while this process lives."""
        if self.line_conn is None or self.rig is None:
            return
        stim = self.rig.stimulator
        fd = stim.line_fd() if hasattr(stim, "line_fd") else None
        if fd is None:
            return
        try:
            st = os.fstat(fd)
        except OSError:
            return
        key = (id(stim), fd, st.st_dev, st.st_ino, st.st_rdev)
        if key == self._line_key:
            return
        from multiprocessing import reduction

        try:
            self.line_conn.send(self.spec.device)
            reduction.send_handle(self.line_conn, fd, os.getppid())
            self._line_key = key
        except (OSError, EOFError, ValueError):  # the application is gone
            pass

    def recover_devices(self, channels: list[int], frequency_hz: float) -> None:
        """The re-arm's device recovery, here where the devices are; clears a pending e-stop."""
        self.rig.recover_devices(channels, frequency_hz)
        with self._loop_lock:
            self._estop_pending = None

    def _run_trial(self, cmd: RunTrial) -> TrialDone:
        """The plan's trial through the one set-up (`trial.setup`), on this thread, with the
        live table and the benchmark's probe attached and the garbage collector frozen."""
        from fesapp.session.faults import FaultPlan
        from fesapp.session.realtime.priority import place_threads
        from fesapp.session.trial.setup import TrialSetUp

        plan = cmd.plan
        faults = FaultPlan(list(cmd.faults), plan.period_s) if cmd.faults else None
        # Threads the device calls started since the last trial (keep-alive, mock arm) took
        # the priority of the thread that started them: all below the loop now (see there).
        place_threads(self._grant, self._top)
        gc.collect()  # before the schedule starts: a full collection takes tens of ms
        gc.freeze()  # what exists now is never scanned during the trial
        gc.disable()
        try:
            setup = TrialSetUp(self.rig, plan, faults)
            loop = setup.prepare()  # on the real clock: waits for fresh frames, draining the bus
            probe = self._install_probe(loop, plan.N)
            self.live.begin(cmd.seq, len(plan.stimulation_map.channels))
            loop.on_sample = self.live.write
        except BaseException as exc:
            gc.enable()
            gc.unfreeze()
            return TrialDone(cmd.seq, None, None, _portable(exc))
        with self._loop_lock:
            self._loop = loop
            pending = self._estop_pending
        if pending is not None:  # an e-stop arrived while this trial was on its way
            loop.request_stop(*pending)
        self.live.loop_beat()
        self.live.set_running(True)  # the application's guard now expects a beat per sample
        try:
            result = setup.run()
        finally:
            self.live.set_running(False)
            gc.enable()
            gc.unfreeze()
            with self._loop_lock:
                self._loop = None
        if result.stop_written_at is not None:
            self.stops.append((result.abort_kind or "stop", result.stop_written_at))
        if probe is not None:
            self._probe_done(probe, cmd.seq, plan.period_s)
        return TrialDone(cmd.seq, result, plan.stepper)

    # --- what the application asks of the devices here besides trials ---------------------
    def wire(self, since: float = 0.0) -> list[tuple[float, int, tuple[int, ...]]] | None:
        """Mock rigs: the frames the emulated device received since `since` (time, command,
        pulse widths), for tests and benchmarks in the application process; None when the
        device is not emulated here. `since` goes to the emulator (or the mock world's), so
        only the new part of its record is copied or crosses the world's process boundary."""
        emulator = self.rig.emulator
        if emulator is None:
            return None
        return [
            (
                e.time,
                int(e.command),
                tuple(p.pulse_width_us for p in getattr(e.message, "pulses", ())),
            )
            for e in emulator.received(None, since)
        ]

    def stimulator_figures(self, updates_per_s: float) -> dict[str, Any]:
        """`fesapp bench realtime`: what the stimulator driver and its emulator saw."""
        from fesapp.session.realtime.probe import stimulator_figures

        return stimulator_figures(self.rig.stimulator, self.rig.emulator, updates_per_s)

    def updates_sent(self) -> int:
        """`fesapp bench realtime`: the stimulator driver's count of updates sent so far."""
        return int(getattr(self.rig.stimulator, "updates_sent", 0))

    def stimulating(self) -> bool | None:
        """Mock rigs: whether the emulated device is delivering pulses (None: real device)."""
        emulator = self.rig.emulator
        return None if emulator is None else bool(emulator.stimulating)

    # --- the benchmark's probe (off unless `fesapp bench realtime` asked for it) -----------
    def _install_probe(self, loop: Any, N: int) -> Any:
        if not self._probe_on:
            return None
        from fesapp.session.realtime.probe import LoopProbe

        probe = LoopProbe(N)
        probe.install(loop)
        return probe

    def _probe_done(self, probe: Any, seq: int, period_s: float) -> None:
        try:
            probe.close()
            self._long_periods += probe.explain(seq)
            self._phases.append(probe.phase_figures(seq, period_s))
            del self._phases[:-PROBE_LIST_MAX]
            self._census = {"before_trial": probe.census_before, "after_trial": probe.threads()}
        except Exception as exc:  # a broken benchmark probe never breaks the trial
            self._long_periods.append({"trial": seq, "probe_error": repr(exc)})

    def probe_report(self) -> dict[str, Any] | None:
        """`fesapp bench realtime`: every period over 15 ms explained, each trial's phases per
        sample (p50 / p99 / max), and this process's threads with their scheduling (None when
        the probe is off)."""
        if not self._probe_on:
            return None
        from fesapp.session.realtime.probe import summarize, thread_census

        return {
            "long_periods_total": len(self._long_periods),
            "long_periods": self._long_periods[:PROBE_LIST_MAX],  # the summary counts all
            "summary": summarize(self._long_periods),
            "phases": self._phases,
            "threads": self._census or {"now": thread_census()},
        }

    # --- listener thread --------------------------------------------------------------------
    def _listen(self) -> None:
        while True:
            self.live.beat()  # the application's guard watches this
            try:
                if self.conn.poll(self._listen_timeout()):
                    msg = self.conn.recv()
                    self._last_heard = time.monotonic()
                    self._silence_reported = False
                    if isinstance(msg, EStop):
                        self._estop(msg.kind, msg.detail)
                    elif not isinstance(msg, Heartbeat):
                        self._queue.put(msg)
                        if isinstance(msg, Shutdown):
                            return
                elif (
                    not self._silence_reported
                    and time.monotonic() - self._last_heard > HEARTBEAT_TIMEOUT_S
                ):
                    self._silence_reported = True
                    self._estop(
                        "heartbeat-lost",
                        f"no word from the application for {HEARTBEAT_TIMEOUT_S:g} s",
                        remember=False,
                    )
            except (EOFError, OSError):  # the application died: its end of the channel closed
                self._estop("application-lost", "the application ended", remember=False)
                self._queue.put(None)
                return

    def _listen_timeout(self) -> float:
        """Wait for a message until the heartbeat would be overdue, not a fixed poll: every
        wake-up of this top-level thread takes the GIL, and a 2 ms poll took it 5 times per
        control period for nothing (a message, an e-stop, wakes the poll at once). At most
        BEAT_POLL_S, so that the application's guard sees this process alive (issue 22)."""
        if self._silence_reported:
            return BEAT_POLL_S
        overdue = HEARTBEAT_TIMEOUT_S - (time.monotonic() - self._last_heard)
        return min(max(overdue, LISTEN_POLL_S), BEAT_POLL_S)  # a sign of life at least that often

    def _estop(self, kind: str, detail: str, remember: bool = True) -> None:
        """Stop now: the running loop writes the stop frame from this thread; between trials
        the stimulator is stopped directly (and a trial already on its way aborts at once)."""
        with self._loop_lock:
            loop = self._loop
            if loop is None and remember:
                self._estop_pending = (kind, detail)
        if loop is not None:
            loop.request_stop(kind, detail)
            return
        with contextlib.suppress(DeviceFault, RuntimeError):
            self.rig.stimulator.emergency_stop()
            self.stops.append((kind, time.monotonic()))

    def _on_term(self) -> None:
        self._estop("terminated", "the real-time process was told to end", remember=False)
        self._queue.put(None)

    # --- helpers ----------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        try:
            with self._send_lock:
                self.conn.send(msg)
        except (OSError, EOFError, ValueError):  # the application is gone: nobody to tell
            pass
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            with self._send_lock, contextlib.suppress(OSError, EOFError, ValueError):
                self.conn.send(Reply(getattr(msg, "seq", 0), error=_portable(exc)))

    def _close_rig(self) -> None:
        if self.rig is None:
            return
        rig, self.rig = self.rig, None
        with self._loop_lock:
            loop = self._loop
        if loop is not None:
            loop.request_stop("application-lost", "closing")
        try:
            rig.close()
        except Exception:  # closing anyway: the device's watchdog stops it
            pass
        finally:
            write_wire_log(self.spec.wire_log, rig, self.stops)


# The one table of the operations the process answers (protocol.OPERATIONS), by type.
HANDLERS: dict[type, Callable[[Worker, Any], Any]] = {
    Connect: lambda w, op: w.rig.stimulator.connect(op.timeout_s),
    Configure: lambda w, op: w.rig.stimulator.configure(list(op.channels), op.frequency_hz),
    Update: lambda w, op: w.rig.stimulator.update(list(op.stimulation)),
    Stop: lambda w, op: w.rig.stimulator.stop(),
    Service: lambda w, op: w.rig.stimulator.service(),
    StartSensor: lambda w, op: w.rig.sensor.start(op.period_s),
    LatestAngle: lambda w, op: w.rig.sensor.latest(),
    StartWorld: lambda w, op: w.rig.start_world(op.period_s),
    RecoverDevices: lambda w, op: w.recover_devices(list(op.channels), op.frequency_hz),
    ImuJoints: lambda w, op: [(j, bool(s.zeroed)) for j, s in w.rig.imu_joints()],
    ZeroRestPose: lambda w, op: w.rig.zero_rest_pose(op.duration_s, op.period_s),
    DeviceIdentities: lambda w, op: w.rig.device_identities(),
    Wire: lambda w, op: w.wire(op.since),
    ArmAngles: lambda w, op: w.rig.arm_angles(op.since) if hasattr(w.rig, "arm_angles") else None,
    Stimulating: lambda w, op: w.stimulating(),
    UpdatesSent: lambda w, op: w.updates_sent(),
    StimulatorFigures: lambda w, op: w.stimulator_figures(op.updates_per_s),
    ProbeReport: lambda w, op: w.probe_report(),
}


def write_wire_log(path: str | None, rig: Any, stops: list[tuple[str, float]]) -> None:
    """Tests: what the emulated device received, for a test process that cannot see it."""
    if not path or rig.emulator is None:
        return
    frames = [
        {
            "time": e.time,
            "command": int(e.command),
            "pulses": [p.pulse_width_us for p in getattr(e.message, "pulses", ())],
        }
        for e in rig.emulator.received()
    ]
    with open(path + ".tmp", "w") as f:
        json.dump({"frames": frames, "stops": stops}, f)
    os.replace(path + ".tmp", path)


def _open_rig(spec: RigSpec) -> LocalRig:
    from fesapp.session.rigs.local import open_bench_rig, open_hardware_rig, open_mock_rig

    if spec.joints:
        return _open_joints_rig(spec)
    if spec.kind == "mock" and spec.mock_world:  # the devices in a process of their own
        from fesapp.session.world.client import open_world_rig

        return open_world_rig(spec.patient, spec.arm_settings, spec.device)
    if spec.kind == "mock":
        return open_mock_rig(
            spec.patient, realtime=True, settings=spec.arm_settings, device=spec.device
        )
    if spec.kind == "bench":  # a real stimulator at the port, a virtual arm and encoder
        return open_bench_rig(spec.serial_url, spec.patient, spec.arm_settings, spec.device)
    if spec.kind == "hardware":
        return open_hardware_rig(
            spec.serial_url, spec.can_interface, spec.can_channel, spec.node_id, spec.device
        )
    raise ValueError(f"rig kind must be 'mock', 'bench' or 'hardware', got {spec.kind!r}")


def _open_joints_rig(spec: RigSpec) -> LocalRig:
    """A multi-joint mock rig: its devices in the mock world, or (mock_world False) as
    threads of this process."""
    from fesapp.session.rigs.local import MockArmSettings, open_multi_mock_rig

    if spec.kind != "mock":
        raise ValueError(f"a multi-joint rig is a mock rig only (for now), got {spec.kind!r}")
    # the session's settings carry the channels its patient's limits chose (joint_channels);
    # without them, joint j on channel j + 1
    settings = spec.arm_settings or MockArmSettings(
        channels=tuple(range(1, len(spec.joints) + 1)), delay_ms=0.0
    )
    if spec.mock_world:
        from fesapp.session.world.client import open_world_joints_rig

        return open_world_joints_rig(
            spec.patient, spec.joints, settings, spec.device, spec.sensors
        )
    return open_multi_mock_rig(
        spec.patient, spec.joints, settings, device=spec.device, realtime=True,
        sensors=spec.sensors or None,
    )  # fmt: skip


def _portable(exc: BaseException) -> BaseException:
    """The exception itself if it survives pickling, else a RemoteError naming it."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RemoteError(
            type(exc).__name__,
            str(exc),
            getattr(exc, "kind", "device"),
            {
                "device_fault": isinstance(exc, DeviceFault),
                "abort_kind": getattr(exc, "abort_kind", None),  # drivers.errors: by its class
            },
        )
