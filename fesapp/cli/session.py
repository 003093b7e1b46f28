"""`fesapp session --mock`: a whole therapy session headless, through the mock devices."""

from __future__ import annotations

import argparse
import sys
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
    config = SessionConfig(mode=args.mode, dwell=dwell, realtime=args.realtime)
    # Faults that can never happen are refused, not silently ignored. Trial indices run to
    # --trials, plus one redo of the voluntary trial per fault that aborts it.
    for spec in specs:
        why = spec.unreachable(config.N * config.Ts, args.trials + len(specs))
        if why:
            raise UsageError(why)
    store, actor, patient_id = open_demo_store(args.db)
    runner = build_session(store, actor, patient_id, config)
    if specs:
        runner.fault_plan = FaultPlan(specs, config.Ts)
    try:
        print(
            f"session {runner.recorder.session_id}: patient {patient_id}, "
            f"{len(runner.engine.bank)} candidates, {args.mode} mode, "
            f"{'real' if args.realtime else 'simulated'} time"
        )
        aborted, ramps = _calibrate(runner, args)
        refusal = runner.stimulation_refusal()
        if refusal is not None:
            print(f"no stimulated trial: {refusal}")
        else:
            for _ in range(args.trials):
                if runner.state is State.SAFE_STOP and not _recover(runner, args):
                    break
                summary = runner.run_trial()
                aborted += summary.status == "aborted"
                _line(summary)
        failed = bool(aborted) or refusal is not None
        reason = f"{aborted} trial(s) or ramp(s) aborted" if aborted else refusal
        runner.end("aborted" if failed else "completed", reason)
        _summary(runner, aborted, ramps)
        if runner.fault_plan is not None:
            for spec in runner.fault_plan.pending():
                print(
                    f"warning: fault {spec.kind}@{spec.trial}:{spec.seconds:g} never happened "
                    "(its trial did not run to that time)",
                    file=sys.stderr,
                )
    finally:
        try:
            if runner.state is not State.ENDED:  # an unexpected error: never left "running"
                runner.end("aborted", "the session command stopped with an error")
        finally:
            runner.close()
            store.close()
    return EXIT_ABORTED if failed else 0


CALIBRATION_ATTEMPTS = 3  # per step; each aborted attempt is shown and counted


def _calibrate(runner, args: argparse.Namespace) -> tuple[int, int]:
    """The voluntary trial, then the ramp (or the configured map confirmed by --no-ramp), each
    redone after a logged re-arm when it aborts. Returns (aborted runs, ramp runs)."""
    from fesapp.session.state import State

    aborted = ramps = 0
    for _ in range(CALIBRATION_ATTEMPTS):
        summary = runner.calibrate()
        _line(summary)
        if summary.status == "complete":
            break
        aborted += 1
        if not _recover(runner, args):
            return aborted, ramps
    if not runner.voluntary_done or runner.state is not State.READY:
        return aborted, ramps
    if args.no_ramp:
        c = runner.map.channels[0]
        runner.confirm_map("the headless command", "--no-ramp: the configured map, no ramp")
        print(
            f"ramp: skipped (--no-ramp); configured map threshold {c.threshold_us:.1f} us, "
            f"gain {c.gain_us:.1f} us per unit input, confirmed by --no-ramp",
            flush=True,
        )
        return aborted, ramps
    for _ in range(CALIBRATION_ATTEMPTS):
        ramp = runner.calibrate_ramp()
        ramps += 1
        if ramp.status == "complete":
            print(
                f"ramp: motor threshold {ramp.motor_threshold_us} us, target movement at "
                f"{ramp.target_us} us; map threshold {ramp.threshold_us:.1f} us, gain "
                f"{ramp.gain_us:.1f} us per unit input",
                flush=True,
            )
            if ramp.target_us is None:
                print(
                    f"ramp: the target movement was not reached within the limits (reached "
                    f"{ramp.reached_rad:.2f} rad): the map is not calibrated",
                    flush=True,
                )
            break
        aborted += 1
        print(f"ramp: ABORTED   {ramp.abort_kind}: {ramp.abort_detail}", flush=True)
        if not _recover(runner, args):
            break
    return aborted, ramps


def _recover(runner, args: argparse.Namespace) -> bool:
    """After a safe stop: the logged automatic re-arm, or the end (--on-fault end)."""
    if args.on_fault == "end":
        print("safe stop: ending the session (--on-fault end)")
        return False
    pause = runner.settings.rearm_pause_s
    print(f"safe stop: automatic re-arm after {pause:g} s (logged)")
    if args.realtime:
        time.sleep(pause)
    try:
        runner.rearm(who="headless automatic re-arm")
    except Exception as exc:
        print(f"re-arm failed ({exc}): ending the session")
        return False
    return True


def _summary(runner, aborted: int, ramps: int) -> None:
    n_aborted = sum(t.status == "aborted" for t in runner.trials)
    head = (
        f"summary: {len(runner.trials)} trials ({n_aborted} aborted), {ramps} ramp(s) "
        f"({aborted - n_aborted} aborted)"
    )
    done = [t for t in runner.trials if t.status == "complete" and t.error_intent]
    if done:
        first, last = done[0], done[-1]
        head += (
            f"; error vs intended movement {first.error_intent:.3f} (trial {first.index}) -> "
            f"{last.error_intent:.3f} (trial {last.index}) rad"
        )
    print(f"{head}; session {runner.recorder.session_id} stored")


def _line(s) -> None:
    if s.status == "complete":
        p = s.selected
        role = " (voluntary)" if s.voluntary else ""
        print(
            f"trial {s.index:>2}: complete{role}  model zeta={p['zeta']:g} omega={p['omega']:g} "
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
