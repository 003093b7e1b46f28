"""`fesapp session --mock | --stimulator PORT`: a whole therapy session headless, through the
mock devices, or on a real RehaStim2 at PORT with a virtual arm (the bench test)."""

from __future__ import annotations

import argparse
import logging
import sys

from fesapp.cli.session_common import (
    MAX_TRIALS,
    recover,
    refuse_unreachable,
    session_options,
    warn_pending_faults,
)
from fesapp.errors import UsageError

EXIT_ABORTED = 3

MAX_REDONE = 10  # aborted stimulated trials redone before the session ends

# faults injected through the emulated stimulator, which a bench session does not have
BENCH_UNSUPPORTED_FAULTS = ("stim-error", "serial-disconnect", "loop-freeze")
_DEVICE_NAMES = {"rehastim2": "RehaStim2", "p24": "RehaStim P24 / RehaMove3"}


def _device_problem(port: str | None, exc: Exception) -> str:
    """One line naming the port for a stimulator that cannot be opened or does not answer (the
    fault matched by its class's abort kind, also one from the real-time process)."""
    kind = getattr(exc, "abort_kind", None)  # drivers.errors, also across the process boundary
    text = getattr(exc, "message", "") or str(exc)
    if kind == "stimulator-timeout":
        return (
            f"no stimulator answered on {port} ({text}): is it switched on, in ScienceMode "
            "(RehaStim2: ScienceMode2; P24: ScienceMode4), and on this port?"
        )
    if kind == "serial-disconnect":
        return text if str(port) in text else f"{port}: {text}"
    return f"stimulator at {port or 'mock'}: {text}"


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
        "--rig",
        metavar="NAME",
        help="a saved rig (`fesapp rig add`): its stimulator, device, encoder and "
        "sensor-staleness limit",
    )
    rig.add_argument(
        "--stimulator",
        metavar="PORT",
        help="a real RehaStim2 at PORT (serial device or pyserial URL, e.g. the pty of "
        "`fesapp mock-devices --pty`) driving a virtual arm and emulated encoder; real time",
    )
    p.add_argument(
        "--can-interface",
        metavar="NAME",
        help="with --stimulator: the elbow encoder is a real CANopen node on this python-can "
        "interface (e.g. slcan for a CANable adapter, socketcan) instead of the emulated one",
    )
    p.add_argument(
        "--can-channel",
        metavar="CHANNEL",
        help="the CAN channel of --can-interface (slcan: the adapter's serial port, e.g. "
        "/dev/ttyACM0 or the encoder pty of `fesapp mock-devices --pty`; socketcan: can0)",
    )
    p.add_argument(
        "--device",
        choices=("rehastim2", "p24"),
        default=None,
        help="the stimulator: RehaStim2 (ScienceMode2) or RehaStim P24 / RehaMove3 "
        "(ScienceMode4 mid level); default rehastim2",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=10,
        help="completed stimulated trials after calibration (an aborted trial is redone, "
        f"not counted; after {MAX_REDONE} aborted ones the session ends)",
    )
    p.add_argument(
        "--db",
        metavar="URL",
        help="database URL (default: the demo database). Any other database needs a real "
        "login (FESAPP_USER/FESAPP_PASSWORD or a prompt) and --patient",
    )
    p.add_argument(
        "--patient",
        metavar="CODE",
        help="the patient's pseudonym code (default: the demo patient of the demo database)",
    )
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
        default=None,
        metavar="MS",
        help="oldest elbow angle the loop may act on, in ms (more than one period, at most "
        "100; default 50)",
    )
    p.add_argument(
        "--muscle-delay-ms",
        type=float,
        default=None,
        metavar="D",
        help="--mock: the virtual muscle's electromechanical delay in ms, on top of the rig's "
        "own timing (0-200, default 30)",
    )
    p.add_argument(
        "--joints",
        metavar="J1[:SENSOR],J2[,J3]",
        help="--mock: a multi-joint session, e.g. shoulder,elbow,wrist (joint j on channel j; "
        "simulated time; each channel's stimulation ramp, or --no-ramp). A joint's angle "
        "sensor after a colon: encoder (the default) or imu, two Xsens MTi on the segments "
        "it links (shoulder trunk->upper arm, elbow upper arm->forearm, wrist "
        "forearm->hand), e.g. shoulder:imu,elbow,wrist:imu; with an IMU joint the rest pose "
        "is zeroed first (docs/imu.md)",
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


def _open(args: argparse.Namespace):  # -> (Store, Actor, patient id)
    """The demo database with its demo account, or any other fesapp database with a real
    login and `--patient`: the public demo account never enters a clinical database."""
    from fesapp.cli.login import login
    from fesapp.demo import NotADemoDatabase, open_demo_store
    from fesapp.store import StoreError, open_store

    try:
        store, actor, patient_id = open_demo_store(args.db)
    except NotADemoDatabase:
        pass
    except StoreError as exc:
        raise UsageError(f"cannot open the database: {exc}") from exc
    else:
        if args.patient not in (None, "DEMO-001"):
            store.close()
            raise UsageError("the demo database has only the demo patient DEMO-001")
        return store, actor, patient_id
    try:
        store = open_store(args.db, create=False)
    except StoreError as exc:
        raise UsageError(f"cannot open the database: {exc}") from exc
    try:
        if not args.patient:
            raise UsageError(
                f"{store.url} is not the demo database: give --patient CODE (and log in)"
            )
        actor = login(store, "a therapist's login (this is not the demo database)")
        with store.unit_of_work(actor) as repo:
            patient_id = repo.get_patient_by_code(args.patient.strip()).id
    except StoreError as exc:
        store.close()
        raise UsageError(str(exc)) from exc
    except BaseException:
        store.close()
        raise
    return store, actor, patient_id


def _apply_saved_rig(args: argparse.Namespace) -> dict | None:
    """--rig NAME: the saved rig's settings fill the options it holds (given twice is an
    error, not a silent choice); returns what the session's record keeps of it."""
    saved_rig = None
    if args.rig is not None:
        from fesapp.session.rigs.saved import RigFileError, get_rig

        try:
            saved = get_rig(args.rig)
        except RigFileError as exc:
            raise UsageError(str(exc)) from None
        given = [
            opt
            for opt, value in (
                ("--device", args.device),
                ("--can-interface", args.can_interface),
                ("--can-channel", args.can_channel),
                ("--sensor-stale-ms", args.sensor_stale_ms),
            )
            if value is not None
        ]
        if given:
            raise UsageError(
                f"{given[0]} comes from the saved rig {saved.name} (`fesapp rig show {saved.name}`)"
            )
        args.stimulator, args.device = saved.stimulator, saved.device
        args.can_interface, args.can_channel = saved.can_interface, saved.can_channel
        args.sensor_stale_ms = saved.sensor_stale_ms
        saved_rig = {"name": saved.name, "file": saved.source, "settings": saved.settings()}
    args.device = args.device or "rehastim2"
    args.sensor_stale_ms = 50.0 if args.sensor_stale_ms is None else args.sensor_stale_ms
    return saved_rig


def run(args: argparse.Namespace) -> int:
    from drivers.errors import DeviceFault
    from fesapp.session.faults import KINDS, FaultPlan
    from fesapp.session.setup import SessionConfig, build_session
    from fesapp.session.state import State
    from fesapp.store import LimitsError, StoreError, statuses

    if not 1 <= args.trials <= MAX_TRIALS:
        raise UsageError(f"--trials must be 1 to {MAX_TRIALS}, got {args.trials}")
    if args.joints is not None:  # a multi-joint session (issue 25): its own flow
        from fesapp.cli.session_joints import run_joints

        return run_joints(args, _open, EXIT_ABORTED)  # passed in: no import cycle
    saved_rig = _apply_saved_rig(args)
    specs, dwell, stale_s = session_options(args)
    from fesapp.session.rigs.devices import DeviceRangeError

    bench = args.stimulator is not None
    if args.muscle_delay_ms is not None:
        from fesapp.cli.mock_devices import check_muscle_delay

        if args.stimulator is not None or args.rig is not None:
            raise UsageError("--muscle-delay-ms is a setting of the mock rig: use it with --mock")
        check_muscle_delay(args.muscle_delay_ms)
    muscle_delay_ms = 30.0 if args.muscle_delay_ms is None else args.muscle_delay_ms
    real_encoder = bool(args.can_interface or args.can_channel)
    if real_encoder and not (bench and args.can_interface and args.can_channel):
        raise UsageError("--can-interface and --can-channel go together, with --stimulator PORT")
    if real_encoder:  # a real encoder: only the faults a real rig can have on purpose
        bad = [s.kind for s in specs if s.kind not in ("estop", "controller-exception")]
        if bad:
            raise UsageError(
                f"--fault {bad[0]} needs the emulated devices; with a real encoder use "
                "estop, controller-exception"
            )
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
        args.realtime = True  # a real stimulator runs on the real clock
    config = SessionConfig(
        mode=args.mode,
        dwell=dwell,
        realtime=args.realtime,
        device=args.device,
        sensor_stale_s=stale_s,
        hardware="serial" if real_encoder else "bench" if bench else "mock",
        serial_url=args.stimulator,
        can_interface=args.can_interface or "socketcan",
        can_channel=args.can_channel or "can0",
        node_id=saved_rig["settings"].get("node_id", 1) if saved_rig else 1,
        saved_rig=saved_rig,
        muscle_delay_ms=muscle_delay_ms,
    )
    refuse_unreachable(specs, config, args.trials)
    store, actor, patient_id = _open(args)
    try:
        runner = build_session(store, actor, patient_id, config)
    except DeviceRangeError as exc:  # limits or settings the chosen stimulator cannot deliver
        store.close()
        raise UsageError(str(exc)) from exc
    except LimitsError as exc:  # stored limits an older fesapp accepted, refused today
        try:
            raise UsageError(_limits_refusal(store, actor, patient_id, exc)) from None
        finally:
            store.close()
    except DeviceFault as exc:  # the stimulator cannot be opened, or nothing answers
        store.close()
        raise UsageError(_device_problem(args.stimulator, exc)) from None
    except (StoreError, LookupError, ValueError) as exc:  # no limits, a disabled account, ...
        store.close()
        raise UsageError(f"cannot start the session: {exc}") from exc
    except BaseException:
        store.close()
        raise
    if specs:
        runner.fault_plan = FaultPlan(specs, config.Ts)
    try:
        where = f", {_DEVICE_NAMES[args.device]} at {args.stimulator} with a virtual arm"
        if real_encoder:
            where = (
                f", {_DEVICE_NAMES[args.device]} at {args.stimulator}, encoder on "
                f"{args.can_interface}:{args.can_channel}"
            )
        where = where if bench else f", mock rig (muscle delay {muscle_delay_ms:g} ms)"
        if saved_rig:
            where += f" (saved rig {saved_rig['name']})"
        print(
            f"session {runner.recorder.session_id}: patient {patient_id}, "
            f"{len(runner.engine.bank)} candidates, {args.mode} mode, "
            f"{'real' if config.realtime else 'simulated'} time" + where
        )
        _identity(runner.rig.description.get("devices") or {}, real_encoder)
        _priority(runner.rig)
        aborted, ramps, ended_by = _calibrate(runner, args)
        refusal = runner.stimulation_refusal()
        if refusal is not None:
            print(f"no stimulated trial: {refusal}")
            ended_by = ended_by or refusal
        else:
            # --trials counts completed stimulated trials: an aborted one is redone, not
            # counted (at most MAX_REDONE of them, then the session ends).
            completed = redone = 0
            while completed < args.trials:
                if runner.state is State.SAFE_STOP:
                    if redone >= MAX_REDONE:
                        ended_by = f"more than {MAX_REDONE} trials aborted"
                        print(f"safe stop: ending the session ({ended_by})")
                        break
                    ended_by = recover(runner, args)
                    if ended_by:
                        break
                summary = runner.run_trial()
                aborted += summary.status == "aborted"
                completed += summary.status == "complete"
                redone += summary.status != "complete"
                _line(summary, runner.engine.config.Ts)
        failed = bool(aborted) or refusal is not None
        # statuses: COMPLETED however many trials aborted, ABORTED only if a fault ended it
        status = statuses.end_status(ended_by is not None)
        runner.end(status, ended_by)
        _summary(runner, aborted, ramps, status)
        warn_pending_faults(runner)
    finally:
        try:
            if runner.state is not State.ENDED:  # an unexpected error: never left "running"
                runner.end(statuses.ABORTED, "the session command stopped with an error")
        finally:
            runner.close()
            store.close()
    return EXIT_ABORTED if failed else 0


def _limits_refusal(store, actor, patient_id: int, exc: Exception) -> str:
    """Why the session cannot start, naming each stored limit that today's bounds refuse, its
    bound and the command that fixes it (the same lines as `fesapp db check`)."""
    from fesapp.store.limit_check import current_limit_problems

    with store.unit_of_work(actor) as repo:
        problems = current_limit_problems(repo.db, patient_id)
    if not problems:
        return f"cannot start the session: the patient's limits are not valid: {exc}"
    return "cannot start the session: the stored safety limits break today's bounds: " + "; ".join(
        p.sentence() for p in problems
    )


CALIBRATION_ATTEMPTS = 3  # per step; each aborted attempt is shown and counted


def _calibrate(runner, args: argparse.Namespace) -> tuple[int, int, str | None]:
    """The voluntary trial, then the ramp (or the configured map confirmed by --no-ramp), each
    redone after a logged re-arm when it aborts. Returns (aborted runs, ramp runs, what ended
    the session early or None)."""
    from fesapp.session.state import State
    from fesapp.units import deg
    from fesapp.wording import degrees_text

    aborted = ramps = 0
    runs: list = []  # every voluntary run, each shown as it ends

    def shown(summary) -> None:
        runs.append(summary)
        _line(summary, runner.engine.config.Ts)

    while len(runs) < CALIBRATION_ATTEMPTS:
        # run again by the runner when complete with missing samples (not learnt from)
        summary = runner.calibrate_until_learnt(CALIBRATION_ATTEMPTS - len(runs), shown)
        if summary.status == "complete":  # learnt from, or not within the attempts
            break
        aborted += 1
        ended_by = recover(runner, args)
        if ended_by:
            return aborted, ramps, ended_by
    if not runner.voluntary_done or runner.state is not State.READY:
        return aborted, ramps, None
    if args.no_ramp:
        c = runner.map.channels[0]
        runner.confirm_map("the headless command", "--no-ramp: the configured map, no ramp")
        print(
            f"ramp: skipped (--no-ramp); configured map threshold {c.threshold_us:.1f} us, "
            f"gain {c.gain_us:.1f} us per unit input, confirmed by --no-ramp",
            flush=True,
        )
        return aborted, ramps, None
    for _ in range(CALIBRATION_ATTEMPTS):
        ramp = runner.calibrate_ramp()
        ramps += 1
        if ramp.status == "complete":
            print(
                f"ramp: motor threshold {ramp.motor_threshold_us} us, target movement at "
                f"{ramp.target_us} us; map threshold {ramp.threshold_us:.1f} us, gain "
                f"{ramp.gain_us:.1f} us per unit input"
                + (f"; {ramp.delay_sentence()}" if ramp.delay_s is not None else ""),
                flush=True,
            )
            if ramp.target_us is None:
                print(
                    f"ramp: the target movement was not reached within the limits (reached "
                    f"{deg(ramp.reached_rad):.1f}°): the map is not calibrated",
                    flush=True,
                )
            break
        aborted += 1
        detail = degrees_text(ramp.abort_detail or "")
        print(f"ramp: ABORTED   {ramp.abort_kind}: {detail}", flush=True)
        ended_by = recover(runner, args)
        if ended_by:
            return aborted, ramps, ended_by
    return aborted, ramps, None


def _summary(runner, aborted: int, ramps: int, status: str) -> None:
    n_aborted = sum(t.status == "aborted" for t in runner.trials)
    head = (
        f"summary: {len(runner.trials)} trials ({n_aborted} aborted), {ramps} ramp(s) "
        f"({aborted - n_aborted} aborted), session {status}"
    )
    done = [t for t in runner.trials if t.status == "complete" and t.error_intent]
    if done:
        from fesapp.units import rms_deg

        first, last = done[0], done[-1]
        head += (
            f"; RMS error vs intended movement {rms_deg(first.error_intent, first.samples):.1f}° "
            f"(trial {first.index}) -> {rms_deg(last.error_intent, last.samples):.1f}° "
            f"(trial {last.index})"
        )
    print(f"{head}; session {runner.recorder.session_id} stored")


def _priority(rig) -> None:
    """What the OS granted the real-time process (also the session's note), and a warning
    when it runs without real-time priority."""
    from fesapp.session.realtime.priority import priority_warning

    notice = getattr(rig, "notice", None)
    if notice:
        print(notice, flush=True)
    warning = priority_warning(getattr(rig, "description", {}))
    if warning:
        print(f"warning: {warning}", file=sys.stderr, flush=True)


def _identity(devices: dict, hardware: bool) -> None:
    """What answered on the rig's ports, as the drivers read it at connect (the P24 says who
    it is; the RehaStim2 only its protocol version), on either path: read where the drivers
    run (the real-time process, when there is one)."""
    from fesapp.wording import encoder_text, identity_text

    if "stimulator" in devices:
        print(f"stimulator: {identity_text(devices['stimulator'])}", flush=True)
    if hardware and "encoder" in devices:
        print(f"encoder: {encoder_text(devices['encoder'])}", flush=True)


def _model_text(p, period_s: float, k_shown: bool) -> str:
    from fesapp.units import model_params_text, seconds

    if not k_shown:
        return model_params_text(p.zeta, p.omega, p.k, p.T, period_s)
    return f"ζ {p.zeta:.3g} · ω {p.omega:.3g} rad/s · T {seconds(p.T, period_s):.2f} s"


def _k_shown(c, measured_on: int | None = None) -> str:
    """Clinical mode: the patient's effort k as the therapist should read it (the controller's
    model above may sit elsewhere, e.g. on the fit's bound), flagged when the data do not pin it
    (with the session trial it was last measured on, where it was: its error has grown since).
    `c` is the update's clinical estimate (None in paper mode)."""
    from fesapp.effort_wording import k_cell, stimulation_effect

    k = None if c is None else c.k_shown
    if k is None:
        return ""
    effect = stimulation_effect(getattr(c, "gain", None))
    effect = f"; {effect}" if effect else ""
    if getattr(c, "k_uncertain", False):
        since = "" if measured_on is None else f": last measured on trial {measured_on}"
        return f"; patient's k {k:.2f} (uncertain{since}){effect}"
    # as the TUI words it (effort_wording.k_cell): ' ± <0.01', never a false ' ± 0.00'
    return f"; patient's k {k_cell(k, getattr(c, 'k_se', None))}" + effect


def _line(s, period_s: float) -> None:
    """One trial as the TUI's trial table shows it: duration in seconds, RMS errors in
    degrees, the model the controller uses as zeta/omega/k/T (T in seconds)."""
    from fesapp.effort_wording import next_check_sentence, percent
    from fesapp.units import rms_deg, seconds
    from fesapp.wording import abort_sentence, degrees_text

    duration = seconds(s.samples, period_s)
    missed = f"  {s.missing_note}" if getattr(s, "missing_note", "") else ""  # issue 24
    if s.status == "complete" and s.update is None:  # missing samples: not learnt from
        role = " (voluntary)" if s.voluntary else ""
        print(
            f"trial {s.index:>2}: complete{role}  {duration:.1f} s{missed}  "
            f"max pulse {int(s.result.pulse_us.max())} us",
            flush=True,
        )
    elif s.status == "complete":
        u = s.update
        c = u.clinical  # None in paper mode
        role = " (voluntary)" if s.voluntary else ""
        if c is not None and c.was_check:
            role = f" (check trial, assistance {percent(c.assistance)})"
        errors = []
        for what, norm in (("reference", u.error_reference), ("intended movement", s.error_intent)):
            value = rms_deg(norm, s.samples)
            if value is not None:
                errors.append(f"{value:.1f}° vs {what}")
        p = u.model  # clinical mode: the fitted patient the controller uses
        fitted = "fitted " if u.estimate is not None else ""
        # one k per line: in clinical mode the patient's k follows (_k_shown); the model's own
        # k may sit elsewhere (e.g. the fit's bound) and is not the number a therapist reads
        print(
            f"trial {s.index:>2}: complete{role}  {duration:.1f} s  RMS error "
            f"{', '.join(errors) or 'not computed'}  {fitted}model "
            f"{_model_text(p, period_s, k_shown=c is not None and c.k_shown is not None)}"
            f"{' (switch)' if u.switched else ''}{_k_shown(c, s.k_measured_on)}{missed}  "
            f"max pulse {int(s.result.pulse_us.max())} us",
            flush=True,
        )
        if c is not None and c.next_check:
            print(next_check_sentence(True, c.next_assistance), flush=True)
    else:
        detail = degrees_text(s.abort_detail or "")
        print(
            f"trial {s.index:>2}: ABORTED   {s.abort_kind} after {duration:.2f} s: "
            f"{abort_sentence(s.abort_kind)} ({detail}){missed}",
            flush=True,
        )
