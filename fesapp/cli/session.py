"""`fesapp session --mock | --stimulator PORT`: a whole therapy session headless, through the
mock devices, or on a real RehaStim2 at PORT with a virtual arm (the bench test)."""

from __future__ import annotations

import argparse
import logging
import time

from fesapp.cli import UsageError

EXIT_ABORTED = 3
# faults injected through the emulated stimulator, which a bench session does not have
BENCH_UNSUPPORTED_FAULTS = ("stim-error", "serial-disconnect", "loop-freeze")


def _device_problem(port: str | None, exc: Exception) -> str:
    """One line naming the port for a stimulator that cannot be opened or does not answer."""
    from drivers.rehastim2 import StimulatorLinkLost, StimulatorTimeout

    if isinstance(exc, StimulatorTimeout):
        return (
            f"no RehaStim2 answered on {port} (no Init within 2 s): is it switched on, in "
            "ScienceMode2, and on this port?"
        )
    if isinstance(exc, StimulatorLinkLost):
        return str(exc) if str(port) in str(exc) else f"{port}: {exc}"
    return f"stimulator at {port or 'mock'}: {exc}"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "session",
        help="run a headless session (mock devices)",
        description="Run a whole session through the mock devices: real drivers, "
        "real wire protocols, the virtual arm. Exit 0 when every "
        "trial completed, 3 when any trial was aborted by a fault.",
    )
    rig = p.add_mutually_exclusive_group(required=True)
    rig.add_argument("--mock", action="store_true", help="use emulated devices")
    rig.add_argument(
        "--stimulator",
        metavar="PORT",
        help="a real RehaStim2 at PORT (serial device or pyserial URL, e.g. the pty of "
        "`fesapp mock-devices --pty`) driving a virtual arm and emulated encoder; real time",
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
    from drivers.base import DeviceFault
    from fesapp.demo import open_demo_store
    from fesapp.session.faults import KINDS, FaultPlan, FaultSpec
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
    bench = args.stimulator is not None
    if bench:
        # the driver's fault log would repeat what the one-line error and the trial lines say
        logging.getLogger("drivers").addHandler(logging.NullHandler())
        if not args.stimulator.strip():
            raise UsageError("--stimulator needs a serial port, e.g. /dev/ttyUSB0")
        needs_emulator = [s.kind for s in specs if s.kind in BENCH_UNSUPPORTED_FAULTS]
        if needs_emulator:
            usable = ", ".join(k for k in KINDS if k not in BENCH_UNSUPPORTED_FAULTS)
            raise UsageError(
                f"--fault {needs_emulator[0]} needs the emulated stimulator (--mock); with "
                f"--stimulator use {usable}"
            )
    store, actor, patient_id = open_demo_store(args.db)
    config = SessionConfig(
        mode=args.mode,
        dwell=dwell,
        realtime=args.realtime or bench,
        hardware="bench" if bench else "mock",
        serial_url=args.stimulator,
    )
    try:
        runner = build_session(store, actor, patient_id, config)
    except DeviceFault as exc:
        store.close()
        raise UsageError(_device_problem(args.stimulator, exc)) from None
    if specs:
        runner.fault_plan = FaultPlan(specs, config.Ts)
    aborted = 0
    try:
        print(
            f"session {runner.recorder.session_id}: patient {patient_id}, "
            f"{len(runner.engine.bank)} candidates, {args.mode} mode, "
            f"{'real' if config.realtime else 'simulated'} time"
            + (f", RehaStim2 at {args.stimulator} with a virtual arm" if bench else "")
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
                if config.realtime:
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
