"""A mock session on the real clock (the real-time process and the mock world in processes of
their own, as `fesapp session --mock --realtime`): per trial the error against the intended
movement, the k shown with its ± and flag against the mock patient's true k (`--trials N`,
`--load N`, `--muscle-delay-ms D`).

Targets (issue 24), over trials 6-20 (or 6-N): median RMS error against the intended movement
at most 1.5 degrees; the k shown within 0.1 of the true k on at least 90 % of them; no trial
with missing samples used for learning. `--trials N` counts completed stimulated trials: an
aborted trial is redone (and listed), not counted.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from typing import Any

import numpy as np

from fesapp.bench import calibrate

FIRST_SCORED = 6  # trials 6..N are scored (the first five are the learning's start)
MAX_REDONE = 10


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=int, default=20, metavar="N",
                   help="completed stimulated trials (an aborted one is redone, not counted)")
    p.add_argument("--load", type=int, default=0, metavar="N",
                   help="start N CPU-bound competing processes for the run")
    p.add_argument("--muscle-delay-ms", type=float, default=30.0, metavar="D",
                   help="the virtual muscle's electromechanical delay (0-200 ms, default 30)")
    p.add_argument("--json", metavar="FILE", help="also write the JSON to FILE")  # fmt: skip


def _check(args: argparse.Namespace) -> None:
    from fesapp.errors import UsageError

    if not 1 <= args.trials <= 200:
        raise UsageError(f"--trials must be 1 to 200, got {args.trials}")
    if not 0 <= args.load <= 64:
        raise UsageError(f"--load must be between 0 and 64 processes, got {args.load}")
    if not (math.isfinite(args.muscle_delay_ms) and 0 <= args.muscle_delay_ms <= 200):
        raise UsageError(
            f"--muscle-delay-ms must be between 0 and 200 ms, got {args.muscle_delay_ms:g}"
        )


def trial_row(
    summary: Any, patient: Any, engine_trial: int, shown: Any = None
) -> dict[str, Any]:
    """One trial's figures (`summary`: a runner's TrialSummary). `shown`: the newest learning
    step's update: after a trial that was not learnt from (missing samples) the therapist
    still reads its k, measured on earlier trials (`k_from_earlier_trial`), never on this one."""
    from fesapp.units import rms_deg

    update = summary.update
    earlier = update is None and shown is not None and summary.status == "complete"
    c = getattr(shown if earlier else update, "clinical", None)
    missing = getattr(summary, "missing_samples", None)  # issue 24's other half adds it
    if missing is None:
        missing = getattr(summary.result, "missing_samples", None)
    se = None if c is None else c.k_se
    return {
        "index": summary.index,
        "status": summary.status,
        "abort": None if summary.status == "complete" else f"{summary.abort_kind}: "
        f"{summary.abort_detail}",
        "missing_samples": None if missing is None else int(np.size(missing))
        if not isinstance(missing, int | np.integer) else int(missing),
        "error_intent_deg": rms_deg(summary.error_intent, summary.samples)
        if summary.error_intent is not None else None,
        "k_shown": None if c is None else c.k_shown,
        "k_se": None if se is None or not math.isfinite(se) else float(se),
        "k_uncertain": None if c is None else c.k_uncertain,
        "k_true": float(patient.params(engine_trial).k),
        "used_for_learning": update is not None,
        "k_from_earlier_trial": bool(earlier and c is not None),
        "check_trial": bool(c is not None and c.was_check),
    }  # fmt: skip


def summarise(rows: list[dict[str, Any]], n: int) -> dict[str, Any]:
    """The targets over the scored trials (6..n among the completed stimulated ones)."""
    done = [r for r in rows if r["status"] == "complete" and r["index"] > 0]
    scored = [r for r in done if r["index"] >= FIRST_SCORED][: max(0, n - FIRST_SCORED + 1)]
    errors = [r["error_intent_deg"] for r in scored if r["error_intent_deg"] is not None]
    k_ok = [
        r["k_shown"] is not None and abs(r["k_shown"] - r["k_true"]) <= 0.1 for r in scored
    ]
    median = float(np.median(errors)) if errors else None
    frac = float(np.mean(k_ok)) if k_ok else None
    bad_learning = [
        r["index"] for r in rows if r["used_for_learning"] and (r["missing_samples"] or 0) > 0
    ]
    return {
        "scored_trials": [r["index"] for r in scored],
        "completed": len(done),
        "aborted": sum(r["status"] != "complete" for r in rows),
        "median_error_intent_deg": median,
        "fraction_k_within_0.1": frac,
        "trials_with_missing_samples_used_for_learning": bad_learning,
        "targets": {
            "median_error_intent_deg": {"target": 1.5, "met": median is not None and median <= 1.5},
            "fraction_k_within_0.1": {"target": 0.9, "met": frac is not None and frac >= 0.9},
            "missing_samples_used_for_learning": {"target": 0, "met": not bad_learning},
        },
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesapp.bench.realtime import start_load, stop_load
    from fesapp.control.patient import SimulatedPatient
    from fesapp.demo import open_demo_store
    from fesapp.scenarios import builtin
    from fesapp.session.setup import SessionConfig, build_session
    from fesapp.session.state import State

    _check(args)
    config = SessionConfig(
        realtime=True, rt_process=True, mock_world=True, muscle_delay_ms=args.muscle_delay_ms
    )
    sc = builtin("paper")
    patient = SimulatedPatient(sc.patient, config.N, config.Ts, (config.target_rad,))
    rows: list[dict[str, Any]] = []
    ramp_out: dict[str, Any] = {}
    load = start_load(args.load)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            store, actor, patient_id = open_demo_store(f"sqlite:///{tmp}/bench.db")
            runner = build_session(store, actor, patient_id, config, patient=patient)
            try:

                def row(s) -> None:  # every run of the voluntary trial
                    rows.append(trial_row(s, patient, runner.engine.trial))

                calibrate(runner, 5, row)
                for _ in range(5 if runner.voluntary_done else 0):  # else: said below
                    ramp = runner.calibrate_ramp()
                    ramp_out = ramp.as_dict() | {"status": ramp.status}
                    if ramp.status == "complete":
                        break
                    runner.rearm()
                # the ramp aborted every time or found no target: no stimulated trial may run
                # (said in the JSON, not an internal error; seen under load in a README run)
                stopped = runner.stimulation_refusal()
                completed = redone = 0
                while stopped is None and completed < args.trials and redone < MAX_REDONE:
                    if runner.state is State.SAFE_STOP:
                        runner.rearm(who="bench rig")
                    s = runner.run_trial()
                    trial = runner.engine.trial if s.update is not None else runner.engine.trial + 1
                    rows.append(trial_row(s, patient, trial, runner.last_update))
                    completed += s.status == "complete"
                    redone += s.status != "complete"
                description = dict(runner.rig.description)
                runner.end()
            finally:
                runner.close()
                store.close()
    finally:
        stop_load(load)
    return {
        "clock": "real (CLOCK_MONOTONIC): real-time process and mock world processes",
        "load_processes": args.load,
        "muscle_delay_ms": args.muscle_delay_ms,
        "rig": {k: description.get(k) for k in ("kind", "device", "recruitment")},
        "ramp": ramp_out,
        "stopped": None if stopped is None else f"no stimulated trial: {stopped}",
        "trials": rows,
        "summary": summarise(rows, args.trials),
    }
