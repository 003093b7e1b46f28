"""`fesapp session --mock`: a whole therapy session headless, through the mock devices."""

from __future__ import annotations

import argparse
import time

from fesapp.cli import UsageError

EXIT_ABORTED = 3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "session",
        help="run a headless session (mock devices)",
        description="Run a whole session through the mock devices: real drivers, "
        "real wire protocols, the virtual arm. Exit 0 when every "
        "trial completed, 3 when any trial was aborted by a fault.",
    )
    p.add_argument(
        "--mock",
        action="store_true",
        required=True,
        help="use emulated devices (the only headless rig)",
    )
    p.add_argument("--trials", type=int, default=10, help="stimulated trials after calibration")
    p.add_argument("--db", metavar="URL", help="database URL (default: the demo database)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run on the real clock (default: simulated time, as fast as possible)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND@TRIAL:SECONDS",
        help="inject a fault, e.g. estop@3:1.5 (repeatable)",
    )
    p.add_argument(
        "--sensor-stale-ms",
        type=float,
        default=50.0,
        metavar="MS",
        help="oldest elbow angle the loop may act on, in ms (more than one period, at most "
        "100; default 50)",
    )
    p.add_argument("--mode", choices=("paper", "clinical"), default="clinical")
    p.add_argument("--dwell", help="dwell in trials, or 'auto' (default: the mode's)")
    p.add_argument(
        "--no-ramp",
        action="store_true",
        help="skip the stimulation-ramp calibration (use the configured map)",
    )
    p.add_argument(
        "--on-fault",
        choices=("rearm", "end"),
        default="rearm",
        help="after a faulted trial: automatic re-arm after a logged pause "
        "(default), or end the session",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fesapp.demo import open_demo_store
    from fesapp.session.faults import FaultPlan, FaultSpec
    from fesapp.session.setup import SessionConfig, build_session
    from fesapp.session.state import State

    if args.trials < 1:
        raise UsageError(f"--trials must be >= 1, got {args.trials}")
    try:
        specs = [FaultSpec.parse(f) for f in args.fault]
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    dwell = args.dwell
    if dwell not in (None, "auto"):
        try:
            dwell = int(dwell)
        except ValueError:
            raise UsageError(f"--dwell must be a whole number or 'auto', got {dwell!r}") from None
    from fesapp.session.runner import validate_sensor_stale

    stale_s = args.sensor_stale_ms / 1e3
    try:
        validate_sensor_stale(stale_s, SessionConfig.Ts)
    except ValueError as exc:
        raise UsageError(f"--sensor-stale-ms: {exc}") from None
    store, actor, patient_id = open_demo_store(args.db)
    config = SessionConfig(
        mode=args.mode, dwell=dwell, realtime=args.realtime, sensor_stale_s=stale_s
    )
    runner = build_session(store, actor, patient_id, config)
    if specs:
        runner.fault_plan = FaultPlan(specs, config.Ts)
    aborted = 0
    try:
        print(
            f"session {runner.recorder.session_id}: patient {patient_id}, "
            f"{len(runner.engine.bank)} candidates, {args.mode} mode, "
            f"{'real' if args.realtime else 'simulated'} time"
        )
        _line(runner.calibrate())
        if not args.no_ramp and runner.state is State.READY:
            ramp = runner.calibrate_ramp()
            print(
                f"ramp: motor threshold {ramp.motor_threshold_us} us, target movement at "
                f"{ramp.target_us} us; map threshold {ramp.threshold_us:.1f} us, gain "
                f"{ramp.gain_us:.1f} us per unit input",
                flush=True,
            )
        for _ in range(args.trials):
            if runner.state is State.SAFE_STOP:
                if args.on_fault == "end":
                    print("safe stop: ending the session (--on-fault end)")
                    break
                pause = runner.settings.rearm_pause_s
                print(f"safe stop: automatic re-arm after {pause:g} s (logged)")
                if args.realtime:
                    time.sleep(pause)
                try:
                    runner.rearm(who="headless automatic re-arm")
                except Exception as exc:
                    print(f"re-arm failed ({exc}): ending the session")
                    break
            summary = runner.run_trial()
            aborted += summary.status == "aborted"
            _line(summary)
        status = "aborted" if aborted else "completed"
        runner.end(status, f"{aborted} trial(s) aborted" if aborted else None)
        done = [t for t in runner.trials if t.status == "complete" and t.error_intent]
        if done:
            first, last = done[0], done[-1]
            print(
                f"summary: {len(runner.trials)} trials ({aborted} aborted); error vs intended "
                f"movement {first.error_intent:.3f} (trial {first.index}) -> "
                f"{last.error_intent:.3f} (trial {last.index}) rad; session "
                f"{runner.recorder.session_id} stored"
            )
    finally:
        runner.close()
        store.close()
    return EXIT_ABORTED if aborted else 0


def _line(s) -> None:
    if s.status == "complete":
        p = s.selected
        print(
            f"trial {s.index:>2}: complete  model zeta={p['zeta']:g} omega={p['omega']:g} "
            f"k={p['k']:g} T={p['T']}{' (switch)' if s.update.switched else ''}  "
            f"|B_q r-y|={s.update.error_reference:.3f}  |B* r-y|={s.error_intent:.3f}  "
            f"max pulse {int(s.result.pulse_us.max())} us",
            flush=True,
        )
    else:
        print(
            f"trial {s.index:>2}: ABORTED   {s.abort_kind}: {s.abort_detail} "
            f"(after {s.samples} samples)",
            flush=True,
        )
