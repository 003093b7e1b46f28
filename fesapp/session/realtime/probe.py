"""The real-time process's benchmark hook (`fesapp bench realtime`): what made a period long,
and what the stimulator driver and its emulator saw.

It lives in the session because the production real-time worker installs it (the benchmark
package is above the session and is never imported by it); `fesapp.bench.realtime` reads it.

Installed by the real-time process on each trial's loop when the benchmark sets PROBE_ENV
before starting it (the product loop carries no instrumentation of its own). Per sample it
timestamps the phases (sensor read, stimulator send, the control step between them, the wait
for the next deadline) and, at each phase boundary, reads the loop thread's CPU time and its
run-queue wait (/proc/thread-self/schedstat), and at each wake-up every thread's CPU time. A
period over the limit is then explained by the phase that was late and by what the loop thread
did meanwhile:

- runnable, not running (run-queue wait): another thread or process had the CPU;
- running (CPU time beyond the phase's typical cost): the work itself, or, in a virtual
  machine, the host taking the virtual CPU (steal is counted as the guest thread's CPU time);
- blocked (neither): waiting for the interpreter lock (GIL) or a driver lock held by another
  thread, or inside a system call (e.g. the kernel waiting for its tty worker); the thread of the
  process that used the most CPU in that period is named.

A sensor made of parts (`drivers.joints.JointSensors`: one sensor per joint) has each part's
read timed too, with the loop thread's blocked time in it (neither running nor runnable), and
every trial's phases are summed up per sample (`phase_figures`: p50 / p99 / max of the sensor
read, each part's read, the control step and the stimulator send), not only the long periods.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading
import time
from typing import Any

import numpy as np

PROBE_ENV = "FESAPP_RT_PROBE"
LONG_PERIOD_S = 0.015
# columns of the per-sample table
READ0, READ1, SEND0, SEND1, WAIT0, TARGET, WOKE = range(7)
RQ_START, RQ_WAIT, RQ_WOKE, CPU_START, CPU_WAIT, CPU_WOKE = range(7, 13)
RUNS_WAIT, RUNS_WOKE, STEAL_WAIT, STEAL_WOKE = range(13, 17)
COLUMNS = 17
USER_HZ = 100  # /proc/stat's unit
POLICIES = {0: "SCHED_OTHER", 1: "SCHED_FIFO", 2: "SCHED_RR", 3: "SCHED_BATCH", 5: "SCHED_IDLE"}


def enabled() -> bool:
    return os.environ.get(PROBE_ENV) == "1"


def _libc_pread() -> Any:
    """pread through ctypes.PyDLL, which keeps the GIL: os.pread releases it, and the loop
    would then wait for whichever thread took it, the very delay the probe looks for."""
    lib = ctypes.PyDLL(ctypes.util.find_library("c"))
    fn = lib.pread
    fn.argtypes = (ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_long)
    fn.restype = ctypes.c_ssize_t
    return fn


_pread = _libc_pread()
_buf = ctypes.create_string_buffer(256)


def _read(fd: int) -> bytes:
    n = _pread(fd, _buf, 256, 0)
    return _buf.raw[: max(n, 0)]


def _schedstat(fd: int) -> tuple[float, float, int]:
    """(CPU time [s], run-queue wait [s], times put on a CPU) of one thread, from its
    schedstat. A sleep woken once adds one run; a wait for the GIL (a futex) after the
    wake-up adds another."""
    fields = _read(fd).split()
    return int(fields[0]) * 1e-9, int(fields[1]) * 1e-9, int(fields[2])


def _steal(fd: int) -> float:
    """The machine's stolen time so far [s] (the host running something else than this
    virtual machine's CPUs), in /proc/stat's 10 ms ticks."""
    return int(_read(fd).split(b"\n", 1)[0].split()[8]) / USER_HZ


def thread_census() -> list[dict[str, Any]]:
    """Every thread of this process: Python name (native threads: none), scheduling policy
    and priority, CPU time and run-queue wait so far."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    out = []
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            policy = os.sched_getscheduler(tid)
            prio = os.sched_getparam(tid).sched_priority
            with open(f"/proc/self/task/{tid}/schedstat", "rb") as f:
                cpu_ns, wait_ns = (int(x) for x in f.read().split()[:2])
        except OSError:  # ended meanwhile
            continue
        out.append(
            {
                "tid": tid,
                "name": names.get(tid, "(native thread, not Python: e.g. OpenBLAS)"),
                "policy": POLICIES.get(policy, str(policy)),
                "priority": prio,
                "cpu_s": round(cpu_ns * 1e-9, 4),
                "runqueue_wait_s": round(wait_ns * 1e-9, 4),
            }
        )
    return out


class _TimedSensor:
    def __init__(self, sensor: Any, probe: LoopProbe) -> None:
        self._sensor, self._probe = sensor, probe

    def latest(self) -> Any:
        p = self._probe
        p.sample_start()
        try:
            return self._sensor.latest()
        finally:
            p.row[READ1] = time.monotonic()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sensor, name)


class _TimedPart:
    """One part of a sensor made of parts (a joint's sensor): its read's wall-clock time and
    the loop thread's blocked time in it go into the probe's part table."""

    def __init__(self, sensor: Any, probe: LoopProbe, index: int) -> None:
        self._sensor, self._probe, self._index = sensor, probe, index

    def latest(self) -> Any:
        p = self._probe
        c0 = time.monotonic()
        try:
            return self._sensor.latest()
        finally:
            p.part_done(self._index, c0)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sensor, name)


class _TimedStimulator:
    def __init__(self, stim: Any, probe: LoopProbe) -> None:
        self._stim, self._probe = stim, probe

    def update_unless(self, stimulation: Any, stopped: Any) -> bool:
        row = self._probe.row
        row[SEND0] = time.monotonic()
        try:
            return self._stim.update_unless(stimulation, stopped)
        finally:
            row[SEND1] = time.monotonic()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stim, name)


class LoopProbe:
    """One trial's probe; `install` before `loop.run`, `explain` after it."""

    def __init__(self, N: int) -> None:
        self.table = np.zeros((N + 1, COLUMNS))
        self.t = -1
        self.row = self.table[0]
        self._fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)  # the loop's thread
        self._stat = os.open("/proc/stat", os.O_RDONLY)
        self._tasks: list[tuple[int, int]] = []
        for tid in os.listdir("/proc/self/task"):
            try:
                fd = os.open(f"/proc/self/task/{tid}/schedstat", os.O_RDONLY)
            except OSError:
                continue
            self._tasks.append((int(tid), fd))
        self.threads_cpu = np.zeros((N + 1, len(self._tasks)))
        self.census_before = thread_census()
        self.part_names: tuple[str, ...] = ()
        self.parts = np.zeros((N + 1, 0, 2))  # per sample and part: read [s], blocked [s]
        self._whole: Any = None  # the sensor whose parts are timed (restored at close)
        self._part_mark = (0.0, 0.0)  # (cpu, runqueue) of the loop thread at the last part

    def install(self, loop: Any) -> None:
        parts = getattr(loop.sensor, "sensors", None)
        if isinstance(parts, tuple) and parts:
            whole = loop.sensor
            untimed = tuple(getattr(x, "_sensor", x) if isinstance(x, _TimedPart) else x
                            for x in parts)  # fmt: skip
            whole.sensors = tuple(_TimedPart(x, self, i) for i, x in enumerate(untimed))
            self._whole, self._untimed = whole, untimed
            names = getattr(whole, "joints", None) or range(len(parts))
            self.part_names = tuple(str(n) for n in names)
            self.parts = np.zeros((len(self.table), len(parts), 2))
        loop.sensor = _TimedSensor(loop.sensor, self)
        loop.stim = _TimedStimulator(loop.stim, self)
        next_sample = loop.schedule.next_sample
        schedule = loop.schedule

        def timed_wait() -> tuple[int, float]:
            row = self.row
            row[WAIT0] = time.monotonic()
            self._snapshot_threads()  # before the sleep: costs the loop nothing after it
            row[CPU_WAIT], row[RQ_WAIT], row[RUNS_WAIT] = _schedstat(self._fd)
            row[STEAL_WAIT] = _steal(self._stat)
            k, woke = next_sample()
            row[WOKE], row[TARGET] = woke, schedule.deadline()
            row[CPU_WOKE], row[RQ_WOKE], row[RUNS_WOKE] = _schedstat(self._fd)
            row[STEAL_WOKE] = _steal(self._stat)
            return k, woke

        schedule.next_sample = timed_wait

    def sample_start(self) -> None:
        self.t += 1
        if self.t >= len(self.table):
            self.t = len(self.table) - 1
        self.row = row = self.table[self.t]
        row[READ0] = time.monotonic()
        row[CPU_START], row[RQ_START], _ = _schedstat(self._fd)
        self._part_mark = (row[CPU_START], row[RQ_START])

    def part_done(self, index: int, started: float) -> None:
        """Part `index` of the sensor was read from `started` to now: its time, and how much
        of it the loop thread was blocked (neither on a CPU nor waiting for one)."""
        now = time.monotonic()
        cpu, rq, _ = _schedstat(self._fd)
        cpu0, rq0 = self._part_mark
        self._part_mark = (cpu, rq)
        wall = now - started
        self.parts[self.t, index] = (wall, max(wall - (cpu - cpu0) - (rq - rq0), 0.0))

    def _snapshot_threads(self) -> None:
        cpu = self.threads_cpu[self.t]
        for i, (_, fd) in enumerate(self._tasks):
            try:
                cpu[i] = _schedstat(fd)[0]
            except OSError:
                cpu[i] = np.nan

    def close(self) -> None:
        if self._whole is not None:  # the rig's sensor as it was
            self._whole.sensors, self._whole = self._untimed, None
        for fd in [self._fd, self._stat] + [fd for _, fd in self._tasks]:
            os.close(fd)
        self._after = thread_census()
        self._tasks_names = {c["tid"]: c["name"] for c in self._after}

    def threads(self) -> list[dict[str, Any]]:
        """The thread census taken when the trial ended."""
        return getattr(self, "_after", None) or thread_census()

    def explain(self, trial: int, limit_s: float = LONG_PERIOD_S) -> list[dict[str, Any]]:
        """Each period over `limit_s` between samples t and t+1, with the late phase."""
        n = self.t + 1
        tab = self.table[:n]
        if n < 2:
            return []
        names = getattr(self, "_tasks_names", {})
        out = []
        period = tab[1:, READ0] - tab[:-1, READ0]
        work = tab[:, WAIT0] - tab[:, READ0]
        after = tab[1:, READ0] - tab[:-1, WOKE]
        typical_work = float(np.median(work[:-1]))
        typical_after = float(np.median(after))
        for t in np.flatnonzero(period > limit_s):
            a, b = tab[t], tab[t + 1]
            send = a[SEND1] - a[SEND0] if a[SEND0] else 0.0
            phases = {
                "sensor_read": a[READ1] - a[READ0],
                "control_step": a[WAIT0] - a[READ0] - (a[READ1] - a[READ0]) - send,
                "stimulator_send": send,
                "sleep": a[WOKE] - a[WAIT0],
                "after_wake": b[READ0] - a[WOKE],
            }
            # three places a period can grow: the sample's own work past the deadline, a
            # late wake-up, or the stretch after the wake-up before the next sensor read
            excess = {
                "work": work[t] - typical_work if a[WAIT0] > a[TARGET] else 0.0,
                "wake-up": a[WOKE] - max(a[TARGET], a[WAIT0]),
                "after wake-up (stop check, before the sensor read)": after[t] - typical_after,
            }
            where = max(excess, key=excess.__getitem__)
            steal, runs, typical = 0.0, 2, 0.0
            if where == "work":
                late_phase = max(
                    ("sensor_read", "control_step", "stimulator_send"), key=phases.__getitem__
                )
                span, typical = work[t], typical_work
                rq = a[RQ_WAIT] - a[RQ_START]
                cpu = a[CPU_WAIT] - a[CPU_START]
                blocked = span - rq - cpu
            elif where == "wake-up":
                late_phase = where
                span = a[WOKE] - a[WAIT0]
                rq = a[RQ_WOKE] - a[RQ_WAIT]
                cpu = a[CPU_WOKE] - a[CPU_WAIT]
                blocked = span - rq - cpu - max(a[TARGET] - a[WAIT0], 0.0)
                steal = a[STEAL_WOKE] - a[STEAL_WAIT]
                runs = int(a[RUNS_WOKE] - a[RUNS_WAIT])
            else:
                late_phase, span = where, after[t]
                rq = b[RQ_START] - a[RQ_WOKE]
                cpu = b[CPU_START] - a[CPU_WOKE]
                blocked = span - rq - cpu
            out.append(
                {
                    "trial": trial,
                    "sample": int(t),
                    "period_ms": round(period[t] * 1e3, 3),
                    "phases_ms": {k: round(v * 1e3, 3) for k, v in phases.items()},
                    "late_phase": late_phase,
                    "late_by_ms": round(excess[where] * 1e3, 3),
                    "loop_thread_ms": {
                        "runqueue_wait": round(rq * 1e3, 3),
                        "cpu": round(cpu * 1e3, 3),
                        "blocked_beyond_plan": round(blocked * 1e3, 3),
                        "times_scheduled_in_wait": runs if where == "wake-up" else None,
                    },
                    "machine_steal_ms": round(steal * 1e3, 1) if where == "wake-up" else None,
                    "cause": _cause(rq, cpu - typical, blocked, where == "wake-up", runs, steal),
                    "busiest_other_thread": self._busiest(t, names),
                }
            )
        return out

    def phase_figures(self, trial: int, period_s: float = 0.01) -> dict[str, Any]:
        """Every sample's phases of the trial, p50 / p99 / max in ms: the sensor read (and each
        of its parts: its read and the loop thread's blocked time in it), the control step, the
        stimulator send (the samples that sent), the loop's own work (read to wait); and how
        many samples' sensor read took a period or more."""
        n = self.t + 1
        tab = self.table[:n]
        if n < 1:
            return {"trial": trial, "samples": 0}
        read = tab[:, READ1] - tab[:, READ0]
        sent = tab[:, SEND0] > 0
        send = np.where(sent, tab[:, SEND1] - tab[:, SEND0], 0.0)
        done = tab[:, WAIT0] > 0  # the last sample has no wait
        work = (tab[:, WAIT0] - tab[:, READ0])[done]
        out: dict[str, Any] = {
            "trial": trial,
            "samples": n,
            "sensor_read_ms": _ms_stats(read),
            "control_step_ms": _ms_stats((tab[:, WAIT0] - tab[:, READ1] - send)[done]),
            "stimulator_send_ms": _ms_stats(send[sent]),
            "sample_work_ms": _ms_stats(work),
            "sensor_reads_over_a_period": int(np.count_nonzero(read >= period_s)),
        }
        if self.part_names:
            parts = self.parts[:n]
            out["sensor_parts"] = {
                name: {
                    "read_ms": _ms_stats(parts[:, i, 0]),
                    "blocked_ms": _ms_stats(parts[:, i, 1]),
                }
                for i, name in enumerate(self.part_names)
            }
        return out

    def _busiest(self, t: int, names: dict[int, str]) -> dict[str, Any] | None:
        """The thread of this process other than the loop that used the most CPU from the
        long period's wait to the next one."""
        if t + 1 > self.t:
            return None
        used = self.threads_cpu[t + 1] - self.threads_cpu[t]
        loop_tid = threading.get_native_id()
        best, best_tid = -1.0, None
        for i, (tid, _) in enumerate(self._tasks):
            if tid != loop_tid and np.isfinite(used[i]) and used[i] > best:
                best, best_tid = float(used[i]), tid
        if best_tid is None or best <= 0:
            return None
        return {"tid": best_tid, "name": names.get(best_tid, "?"), "cpu_ms": round(best * 1e3, 3)}


def _ms_stats(values: np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / max of durations [s], in ms (None: no value)."""
    if not len(values):
        return {"n": 0, "p50": None, "p99": None, "max": None}
    ms = np.asarray(values, dtype=float) * 1e3
    return {
        "n": int(ms.size),
        "p50": round(float(np.percentile(ms, 50)), 3),
        "p99": round(float(np.percentile(ms, 99)), 3),
        "max": round(float(ms.max()), 3),
    }


def _cause(
    rq: float, cpu: float, blocked: float, slept: bool, runs: int = 2, steal: float = 0.0
) -> str:
    """The plain sentence for the largest share of the late interval (`cpu`: beyond the
    stretch's typical cost). A thread blocked beyond its planned sleep that was put on a CPU
    only once in the wait was woken late by its timer (a GIL wait after the wake-up needs a
    second wake-up)."""
    share = {"runqueue": rq, "cpu": cpu, "blocked": blocked}
    kind = max(share, key=share.__getitem__)
    if steal > 0 and steal >= 0.5 * max(share.values()):
        return "the host took the virtual CPU (steal time during the period)"
    if kind == "blocked" and slept and runs <= 1:
        return (
            "timer woke the thread late (the kernel or the virtual machine delivered the "
            "wake-up late; no GIL wait)"
        )
    if kind == "runqueue":
        return "runnable but not running: another thread or process had the CPU"
    if kind == "cpu":
        return (
            "running: the phase used the CPU that long (in a virtual machine this includes "
            "time the host took the virtual CPU)"
        )
    return "blocked: waiting for the interpreter lock (GIL) or a lock held by another thread"


def summarize(long_periods: list[dict[str, Any]]) -> dict[str, Any]:
    """How many long periods each late phase and each cause explains."""
    by_phase: dict[str, int] = {}
    by_cause: dict[str, int] = {}
    for p in long_periods:
        if "late_phase" not in p:  # a probe error, listed as such
            continue
        by_phase[p["late_phase"]] = by_phase.get(p["late_phase"], 0) + 1
        by_cause[p["cause"]] = by_cause.get(p["cause"], 0) + 1
    return {"by_late_phase": by_phase, "by_cause": by_cause}


def stimulator_figures(stim: Any, emu: Any, updates_per_s: float) -> dict[str, Any]:
    """What the RehaStim2 driver saw with the emulator's vendor latency on (2.3: answers
    within 100 ms, on average < 20 ms): pipeline depth, answer latency; `updates_per_s` as
    measured by `update_rate`."""
    lat = np.array(getattr(stim, "answer_latencies", ()), dtype=float) * 1e3
    if hasattr(emu, "figures"):  # the emulator runs in the mock-world process
        emu_figures = emu.figures()
    else:
        emu_figures = {
            "latency": repr(getattr(emu, "latency", None)),
            "overwritten_updates": len(getattr(emu, "overwritten_updates", ())),
            "wrong_mode_answers": len(emu.answers(-3)) if hasattr(emu, "answers") else None,
            "watchdog_expiries": getattr(emu, "watchdog_expiries", None),
        }
    return {
        "emulator_latency": emu_figures["latency"],
        "updates_sent_per_s": updates_per_s,
        "updates_held_by_pacing": getattr(stim, "updates_skipped", 0),
        "answers_outstanding_max": getattr(stim, "max_outstanding", None),
        "answer_latency_ms": {
            "n": int(lat.size),
            "p50": float(np.percentile(lat, 50)) if lat.size else None,
            "p99": float(np.percentile(lat, 99)) if lat.size else None,
            "max": float(lat.max()) if lat.size else None,
        },
        "overwritten_updates": emu_figures["overwritten_updates"],
        "wrong_mode_answers": emu_figures["wrong_mode_answers"],
        "watchdog_expiries": emu_figures["watchdog_expiries"],
        # the mock world's own timing: how late its arm ticked (a stalled device model)
        "mock_world_tick_late_max_ms": emu_figures.get("world_tick_late_max_ms"),
        "mock_world_ticks_late": emu_figures.get("world_ticks_late"),
    }


def probe_enabled() -> bool:
    """Whether `fesapp bench realtime` asked the real-time process for the probe."""
    return os.environ.get(PROBE_ENV) == "1"
