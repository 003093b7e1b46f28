"""Issue 22 on the path that shows it: the device is a process of its own (`fesapp mock-devices
--pty`, RehaStim2 or P24), the application a stand-in process (rt_stop_parent.py) running a
bench session whose stimulator driver lives in the real-time process. During a stimulated
trial the test SIGKILLs or SIGSTOPs the real-time process at a random moment; the stop is
measured from the device emulator's own pulse record (`mock-devices --record`, times on
CLOCK_MONOTONIC like the test's signal).

Targets: the last pulse within 100 ms of a SIGKILL and within 300 ms of a SIGSTOP (the
devices' own watchdogs: RehaStim2 1.2 s, ScienceMode2 v1.24 2.3; P24 2 s, the vendor's C
library); no stimulation update received after the application's stop; the trials before the
lost one stored; the lost one stored aborted with its samples; export and progress report
exit 0. Real-clock and a few seconds per run: two runs per device and signal.
"""

from __future__ import annotations

import json
import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.session.rt_retry import TimingRetry

pytestmark = [
    pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX"),
    pytest.mark.slow,
    pytest.mark.rt,  # real clock: mock-devices and the real-time process
]
RUNS = 2
LIMIT_S = {signal.SIGKILL: 0.100, signal.SIGSTOP: 0.300}
UPDATES = {"rehastim2": "StartChannelListMode", "p24": "MlUpdate"}
STOPS = {"rehastim2": "StopChannelListMode", "p24": "MlStop"}
ATTEMPTS = 3  # a run whose signal fell outside the stimulation (a trial ended early) is redone


class _Lines:
    """A child's stdout, line by line, with a deadline."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, args=(proc,), daemon=True).start()

    def _pump(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            self.q.put(line)
        self.q.put("")

    def expect(self, word: str, timeout: float) -> list[str]:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self.q.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise AssertionError(f"no {word} line in {timeout} s") from None
            if not line:
                raise AssertionError(f"the process ended before its {word} line")
            if line.startswith(word):
                return line.split(" ", 1)[1].split() if " " in line else []


def _env(tmp_path: Path, db: str) -> dict[str, str]:
    return dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(sys.path),
        FESAPP_DEMO_DB=db,
        FESAPP_DB=db,
        FESAPP_LOG_DIR=str(tmp_path / "logs"),
    )


def _run_once(tmp_path: Path, device: str, sig: int, n: int) -> dict:
    db = f"sqlite:///{tmp_path}/demo-{n}.db"
    env = _env(tmp_path, db)
    record_path = tmp_path / f"record-{n}.json"
    devices = subprocess.Popen(
        [sys.executable, "-m", "fesapp", "mock-devices", "--pty", "--device", device,
         "--record", str(record_path)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
    )  # fmt: skip
    parent = None
    try:
        port = _Lines(devices).expect(f"{device}:", 30)[0]
        parent = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("rt_stop_parent.py")), db, port, device],
            stdout=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        lines = _Lines(parent)
        session_id, worker, line, code = lines.expect("SESSION", 90)
        assert line == "1", "the real-time process handed over no port"
        lines.expect("STIMULATING", 120)
        time.sleep(random.uniform(0.0, 1.5))  # a random moment of the stimulated trial
        signalled = time.monotonic()
        os.kill(int(worker), sig)
        outcome = json.loads(" ".join(lines.expect("TRIAL", 30)))
        lines.expect("DONE", 30)
        assert parent.wait(30) == 0
    finally:
        if parent is not None and parent.poll() is None:
            parent.kill()
        devices.send_signal(signal.SIGINT)  # the record is written at exit
        try:
            devices.wait(15)
        finally:
            devices.kill()
    record = json.loads(record_path.read_text())
    pulses = sorted(p[0] for p in record["pulses"])
    received = record["received"]
    return {
        "db": db,
        "env": env,
        "session_id": int(session_id),
        "code": code,
        "signalled": signalled,
        "outcome": outcome,
        "pulses": pulses,
        "received": received,
    }


def _check_record_and_exports(tmp_path: Path, run: dict, device: str) -> None:
    from fesapp.demo import open_demo_store

    store, actor, _ = open_demo_store(run["db"])
    try:
        with store.unit_of_work(actor) as repo:
            trials = repo.list_trials(run["session_id"])
    finally:
        store.close()
    assert [t.trial_index for t in trials] == list(range(len(trials)))  # none lost
    assert any(t.status == "complete" for t in trials[:-1])  # the calibration
    last = trials[-1]
    assert last.status == "aborted" and "stopped by the application" in last.abort_reason
    assert run["outcome"]["samples"] > 100  # what the live table held when the process died
    for argv in (
        *(["export", str(run["session_id"]), "--format", f] for f in ("json", "csv", "html",
                                                                        "pdf")),
        ["report", "patient", run["code"], "--format", "json"],
    ):  # fmt: skip
        out = tmp_path / f"out-{argv[0]}-{argv[3]}"
        done = subprocess.run(
            [sys.executable, "-m", "fesapp", *argv, "--out", str(out), "--mock"],
            env=run["env"], capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        log = Path(run["env"]["FESAPP_LOG_DIR"]) / "internal-errors.log"
        trace = log.read_text()[-3000:] if log.exists() else ""
        assert done.returncode == 0, (argv, done.stderr[-2000:], trace)


@pytest.mark.parametrize("device", ["rehastim2", "p24"])
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["SIGKILL", "SIGSTOP"])
def test_the_application_stops_the_device_when_the_rt_process_is_lost(tmp_path, device, sig):
    figures = []
    for n in range(RUNS):
        for attempt in range(ATTEMPTS):
            run = _run_once(tmp_path, device, sig, n * ATTEMPTS + attempt)
            t0, pulses = run["signalled"], run["pulses"]
            before = [t for t in pulses if t <= t0]
            if before and t0 - before[-1] < 0.1:  # stimulating when the signal came
                break
            import warnings

            warnings.warn(TimingRetry(f"{device} run {n}: no pulse just before the signal"),
                          stacklevel=1)  # fmt: skip
        else:
            raise AssertionError("the signal never came during stimulation")
        outcome = run["outcome"]
        last = pulses[-1] - t0
        stop_at = outcome["stop_written_at"]
        figures.append(
            f"{device} {signal.Signals(sig).name} run {n}: last pulse {last * 1000:+.0f} ms, "
            f"stop written {(stop_at - t0) * 1000:+.0f} ms, acknowledged "
            f"{outcome['acknowledged']}, {outcome['samples']} samples stored"
        )
        print(figures[-1])
        assert outcome["status"] == "aborted" and outcome["abort_kind"] == "realtime-process"
        assert outcome["why"] == ("ended" if sig == signal.SIGKILL else "froze"), outcome
        assert last <= LIMIT_S[sig], figures[-1]
        # the application stopped it, not the device's watchdog (which expires later, once the
        # ended session stops talking to the device)
        # pulses end with the stop's execution: RehaStim2 10-24 ms latency (docs/spec/vendor),
        # the P24 at once; the margin is the emulator's own scheduling on a loaded machine
        assert pulses[-1] <= stop_at + 0.05, figures[-1]
        stops = [r[0] for r in run["received"] if r[2] == STOPS[device] and r[0] >= t0]
        assert stops, "the device received no stop after the signal"
        late = [r for r in run["received"] if r[2] == UPDATES[device] and r[0] > stops[0]]
        assert late == [], f"stimulation updates after the stop: {late}"
        _check_record_and_exports(tmp_path, run, device)
