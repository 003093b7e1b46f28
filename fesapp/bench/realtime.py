"""Real-time loop on the real clock with mock devices: jitter, overruns, compute per sample."""

from __future__ import annotations

import argparse
import tempfile
import time
from typing import Any

import numpy as np

from drivers.base import MonotonicClock
from fesapp.session.schedule import PeriodicSchedule


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=60.0, help="how long to run trials")


def _stats_us(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values) * 1e6
    if v.size == 0:
        return {"n": 0}
    return {
        "n": int(v.size),
        "p50_us": float(np.percentile(v, 50)),
        "p99_us": float(np.percentile(v, 99)),
        "max_us": float(v.max()),
    }


def idle_baseline(seconds: float, period: float) -> dict[str, Any]:
    """The same schedule with nothing to do: the jitter floor of this machine right now."""
    sched = PeriodicSchedule(MonotonicClock(), period)
    wakes = [sched.clock.now()]
    for _ in range(int(seconds / period)):
        wakes.append(sched.wait_next())
    return {
        "lateness": _stats_us(np.array(sched.lateness)),
        "max_period_ms": float(np.diff(wakes).max() * 1e3),
        "overruns": sched.overruns,
    }


def step_baseline(samples: int = 400, period: float = 0.01) -> dict[str, Any]:
    """The same control step without devices, run back to back ("hot") and once per period
    with sleeps between ("cold", as on the rig): what a step costs on this machine either way."""
    from drivers.base import AngleSample
    from fesapp.control.engine import EmmilcEngine
    from fesapp.demo import DEMO_LIMITS
    from fesapp.scenarios import builtin
    from fesapp.session.stimmap import ChannelCalibration, StimulationMap
    from fesapp.session.supervisor import SafetySupervisor

    sc = builtin("paper")
    engine = EmmilcEngine(sc.bank(), sc.config)
    engine.update(np.zeros((sc.config.N, 1)), np.full((sc.config.N, 1), 0.1))
    smap = StimulationMap((ChannelCalibration(1, 60.0, 80.0, 30),))
    sup = SafetySupervisor(DEMO_LIMITS, period, smap, 25.0)
    sup.arm()
    out = {}
    for mode in ("hot", "cold"):
        stepper = engine.stepper()
        cpu = []
        for t in range(min(samples, sc.config.N)):
            c0 = time.thread_time()
            sup.check_sensor(1.0, AngleSample(0.5, 1.0))
            pw = sup.clamp(t, smap.pulse_widths(stepper.input(t)))
            smap.stimulation(pw)
            stepper.update(t, smap.applied_input(pw), np.full(1, 0.5))
            cpu.append(time.thread_time() - c0)
            if mode == "cold":
                time.sleep(period)
        out[mode] = _stats_us(np.array(cpu))
    return out


def _stimulator_figures(rig: Any, results: list) -> dict[str, Any]:
    """What the RehaStim2 driver saw with the emulator's vendor latency on (2.3: answers
    within 100 ms, on average < 20 ms): update rate, pipeline depth, answer latency."""
    stim, emu = rig.stimulator, rig.emulator
    seconds = sum(float(r.ended_at - r.started_at) for r in results) or float("nan")
    lat = np.array(getattr(stim, "answer_latencies", ()), dtype=float) * 1e3
    return {
        "emulator_latency": repr(getattr(emu, "latency", None)),
        "updates_sent_per_s": getattr(stim, "updates_sent", 0) / seconds,
        "updates_held_by_pacing": getattr(stim, "updates_skipped", 0),
        "answers_outstanding_max": getattr(stim, "max_outstanding", None),
        "answer_latency_ms": {
            "n": int(lat.size),
            "p50": float(np.percentile(lat, 50)) if lat.size else None,
            "p99": float(np.percentile(lat, 99)) if lat.size else None,
            "max": float(lat.max()) if lat.size else None,
        },
        "overwritten_updates": len(getattr(emu, "overwritten_updates", ())),
        "wrong_mode_answers": len(emu.answers(-3)) if emu is not None else None,
        "watchdog_expiries": getattr(emu, "watchdog_expiries", None),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesapp.demo import open_demo_store
    from fesapp.session.setup import SessionConfig, build_session

    with tempfile.TemporaryDirectory() as tmp:
        store, actor, patient_id = open_demo_store(f"sqlite:///{tmp}/bench.db")
        runner = build_session(store, actor, patient_id, SessionConfig(realtime=True))
        try:
            period = runner.settings.period_s
            baseline = idle_baseline(min(5.0, args.seconds / 4), period)
            step = step_baseline(period=period)
            for _ in range(3):  # a loaded machine can starve the voluntary trial too
                if runner.calibrate().status == "complete":
                    break
                runner.rearm()
            t_end = time.monotonic() + args.seconds
            results = []
            while time.monotonic() < t_end:
                summary = runner.run_trial()
                results.append(summary.result)
                if summary.status != "complete":
                    runner.rearm()
            runner.end()
            stimulator = _stimulator_figures(runner.rig, results)
        finally:
            runner.close()
            store.close()
    late = np.concatenate([r.lateness_s for r in results])
    periods = np.concatenate([np.diff(r.time) for r in results if r.samples > 1])
    compute = np.concatenate([r.compute_s for r in results])
    io = np.concatenate([r.io_s for r in results])
    cpu = np.concatenate([r.compute_cpu_s for r in results])
    return {
        "clock": "real (time.monotonic), mock devices over the real drivers",
        "period_ms": period * 1e3,
        "trials": len(results),
        "aborted": sum(not r.complete for r in results),
        "abort_reasons": [f"{r.abort_kind}: {r.abort_detail}" for r in results if not r.complete],
        "samples": int(late.size),
        "jitter_lateness": _stats_us(late),
        "period_max_ms": float(periods.max() * 1e3),
        "periods_over_15ms": int((periods > 0.015).sum()),
        "overruns": int(sum(r.overruns for r in results)),
        "compute_per_sample": _stats_us(compute),
        "compute_per_sample_note": "wall time of the control step (angle check, NOILC sample "
        "step, map, limits) without the device calls; it includes waits for the GIL behind the "
        "in-process mock devices' threads",
        "compute_cpu_per_sample": _stats_us(cpu),
        "compute_cpu_note": "CPU time of the loop thread for the same step (thread_time, "
        "resolution about 1 us): the work itself, without the waits",
        "device_io_per_sample": _stats_us(io),
        "stimulator": stimulator,
        "idle_schedule_baseline": baseline,
        "control_step_baseline_cpu": step,
        "targets": {"p99_jitter_us": 1000, "max_period_ms": 15, "compute_us": 100},
    }
