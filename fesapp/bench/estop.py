"""E-stop request to stop frame received by the (mock) device, on the real clock."""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from typing import Any

import numpy as np

from protocols import sciencemode2 as sm2


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeat", type=int, default=100, help="e-stops to time (>= 100)")


def _ms(v: list[float]) -> dict[str, float]:
    a = np.array(v) * 1e3
    return {
        "n": len(v),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesapp.demo import open_demo_store
    from fesapp.session.setup import SessionConfig, build_session
    from fesapp.session.state import State

    repeat = max(args.repeat, 100)
    rng = random.Random(7)
    stop_cmd = sm2.Command.STOP_CHANNEL_LIST_MODE
    latencies, acked = [], []
    with tempfile.TemporaryDirectory() as tmp:
        store, actor, patient_id = open_demo_store(f"sqlite:///{tmp}/bench.db")
        runner = build_session(store, actor, patient_id, SessionConfig(realtime=True))
        runner.settings = type(runner.settings)(
            **{**runner.settings.__dict__, "reset_interval_s": 0.05}
        )
        try:
            runner.calibrate()
            runner.confirm_map("the benchmark", "the configured map, no ramp")
            emulator = runner.rig.emulator
            clock = runner.rig.clock
            while len(latencies) < repeat:
                runner.start_trial()
                deadline = time.monotonic() + 5
                while not emulator.stimulating and time.monotonic() < deadline:
                    time.sleep(0.001)
                time.sleep(rng.uniform(0.05, 0.3))  # somewhere in the movement
                t0 = clock.now()
                runner.estop("benchmark")
                runner.wait(5)
                stops = [e.time for e in emulator.received(stop_cmd) if e.time >= t0]
                if stops:
                    latencies.append(stops[0] - t0)
                if runner.state is State.SAFE_STOP:
                    runner.rearm()
            # Baseline in the same run: a plain stop() that also waits for the device's ack.
            for _ in range(repeat):
                t0 = time.perf_counter()
                runner.rig.stimulator.stop()
                acked.append(time.perf_counter() - t0)
            runner.end()
        finally:
            runner.close()
            store.close()
    return {
        "clock": "real (time.monotonic); latency = e-stop call to the emulator's receipt of "
        "StopChannelListMode",
        "estop_to_stop_frame": _ms(latencies),
        "baseline_stop_with_ack_roundtrip": _ms(acked),
        "target_p99_ms": 10,
    }
