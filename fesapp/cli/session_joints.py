"""`fesapp session --mock --joints shoulder,elbow,wrist`: a headless multi-joint session.

Mock devices, on the simulated clock or (--realtime, encoder and IMU joints alike) the real
one, the loop then in the real-time process and the devices in the mock world
(fesapp.session.joints says what is built): with an IMU joint (`--joints
shoulder:imu,elbow,wrist`) the rest-pose zeroing first, then the voluntary
trial, each joint's stimulation ramp in turn (or, --no-ramp, the configured map), then
--trials completed stimulated trials, each aborted one redone after the logged re-arm. Each
trial line gives, per joint, the RMS error against the intended movement (degrees) and the
patient's own effort k with its uncertainty, as a therapist reads them.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from fesapp.errors import UsageError

MAX_REDONE = 5
VOLUNTARY_ATTEMPTS = 3


def run_joints(args: argparse.Namespace, open_store: Callable[[argparse.Namespace], Any],
               exit_aborted: int) -> int:  # fmt: skip
    """The headless multi-joint session; `open_store` and `exit_aborted` are the single-joint
    command's (fesapp.cli.session), passed in."""
    from drivers.xsens.angle_sensor import RestPoseError
    from fesapp.cli.session_common import (
        recover,
        refuse_unreachable,
        session_options,
        warn_pending_faults,
    )
    from fesapp.session.faults import FaultPlan
    from fesapp.session.joints import parse_joint_sensors
    from fesapp.session.setup import SessionConfig, SessionConfigError, build_session
    from fesapp.session.state import State
    from fesapp.store import StoreError, statuses

    if not args.mock:
        raise UsageError("--joints runs on the mock rig only for now: use it with --mock")
    hardware = [
        name
        for name, given in (
            ("--rig", args.rig),
            ("--stimulator", args.stimulator),
            ("--can-interface", args.can_interface),
            ("--can-channel", args.can_channel),
        )
        if given
    ]
    if hardware:
        raise UsageError(
            f"--joints runs on the mock rig only for now: {', '.join(hardware)} "
            "is for single-joint sessions"
        )
    specs, dwell, stale_s = session_options(args)
    if dwell == "auto":
        raise UsageError("--dwell auto is for single-joint sessions: give a number of trials")
    if args.muscle_delay_ms is not None:
        raise UsageError(
            "--joints: each muscle has its own delay (the reach3 scenario's); "
            "--muscle-delay-ms is for the single-joint mock"
        )
    try:
        joints, sensors = parse_joint_sensors(args.joints)
    except ValueError as exc:
        raise UsageError(f"--joints: {exc}") from None
    config = SessionConfig(
        mode=args.mode,
        joints=joints,
        joint_sensors=sensors,
        device=args.device or "rehastim2",
        realtime=args.realtime,
        dwell=dwell,
        sensor_stale_s=stale_s,
    )
    refuse_unreachable(specs, config, args.trials)
    store, actor, patient_id = open_store(args)
    try:
        runner = build_session(store, actor, patient_id, config)
    except RestPoseError as exc:
        store.close()
        raise UsageError(f"cannot start the session: {exc}") from None
    except (SessionConfigError, StoreError, LookupError, ValueError) as exc:
        store.close()
        raise UsageError(f"cannot start the session: {exc}") from None
    except BaseException:
        store.close()
        raise
    if specs:
        runner.fault_plan = FaultPlan(specs, config.Ts)
    failed = False
    try:
        joint_specs = ", ".join(
            f"{j.joint} ({j.muscle}, channel {j.channel}{', imu' if j.sensor == 'imu' else ''})"
            for j in runner.joints
        )
        print(
            f"session {runner.recorder.session_id}: patient {patient_id}, "
            f"{runner.engine.candidates} candidates ({len(joints)} joints: {joint_specs}), "
            f"{args.mode} mode, "
            + (
                "real time (the loop and the drivers in the real-time process, the emulated "
                "devices and the arm in the mock world's)"
                if args.realtime
                else "simulated time"
            )
            + ", mock rig",
            flush=True,
        )
        if runner.rest_pose is not None:
            rest = ", ".join(
                f"{j['joint']} {j['samples']} samples, residual motion {j['motion_deg']:.2f}°"
                for j in runner.rest_pose["rest_pose"]
            )
            print(f"rest pose zeroed: {rest}", flush=True)
        ended_by = _voluntary(runner, config.Ts, args)
        if ended_by is None and not runner.voluntary_done:
            ended_by = "the voluntary trial did not complete"
        if ended_by is not None:
            pass  # the session ends: no ramp
        elif args.no_ramp:
            runner.confirm_map("the headless command", "--no-ramp: the configured map, no ramp")
            print(
                "ramp: skipped (--no-ramp); the configured map confirmed for channels "
                + ", ".join(str(c.channel) for c in runner.map.channels)
                + "; the arm's coupling is not calibrated (no ramps): each joint's k holds the "
                "other joints' pull and is shown as uncertain",
                flush=True,
            )
        else:
            ended_by = _ramps(runner, args)
            if ended_by is None and runner.coupling is not None:
                print(coupling_line(runner.coupling), flush=True)
        refusal = runner.stimulation_refusal()
        if ended_by is None and refusal is not None:
            print(f"no stimulated trial: {refusal}", flush=True)
            ended_by = refusal
        if ended_by is None:
            completed = redone = 0
            while completed < args.trials:
                if runner.state is State.SAFE_STOP:
                    if redone >= MAX_REDONE:
                        ended_by = f"more than {MAX_REDONE} trials aborted"
                        break
                    ended_by = recover(runner, args)
                    if ended_by:
                        break
                summary = runner.run_trial()
                _line(summary, config.Ts)
                completed += summary.status == "complete"
                redone += summary.status != "complete"
        failed = any(t.status == "aborted" for t in runner.trials) or ended_by is not None
        status = statuses.end_status(ended_by is not None)
        runner.end(status, ended_by)
        _summary(runner, status)
        warn_pending_faults(runner)
    finally:
        try:
            if runner.state is not State.ENDED:
                runner.end(statuses.ABORTED, "the session command stopped with an error")
        finally:
            runner.close()
            store.close()
    return exit_aborted if failed else 0


def _voluntary(runner, period_s: float, args: argparse.Namespace) -> str | None:
    """The voluntary trial, VOLUNTARY_ATTEMPTS runs in all, each shown as it ends: run again by
    the runner while a host stall leaves it complete but not learnt from, re-armed here (logged)
    after an abort; `runner.voluntary_done` tells whether it was learnt from. Returns what ended
    the session (--on-fault end, a failed re-arm), or None."""
    from fesapp.cli.session_common import recover
    from fesapp.session.state import State

    runs: list[Any] = []

    def shown(summary) -> None:
        runs.append(summary)
        _line(summary, period_s)

    while len(runs) < VOLUNTARY_ATTEMPTS:
        summary = runner.calibrate_until_learnt(VOLUNTARY_ATTEMPTS - len(runs), shown)
        if summary.status == "complete" or runner.state is not State.SAFE_STOP:
            return None  # learnt from, or not within the attempts
        ended_by = recover(runner, args)
        if ended_by:
            return ended_by
    return None


def _joint_text(j, samples: int) -> str:
    from fesapp.effort_wording import k_cell
    from fesapp.units import rms_deg

    parts = [j.joint]
    rms = rms_deg(j.error_intent, samples)
    if rms is not None:
        parts.append(f"{rms:.1f}°")
    if j.k_shown is not None:
        k = f"k {j.k_shown:.2f} (uncertain)" if j.k_uncertain else f"k {k_cell(j.k_shown, j.k_se)}"
        parts.append(k)
    if j.check_trial:
        parts.append("check trial")
    return " ".join(parts)


def _line(s, period_s: float) -> None:
    from fesapp.units import seconds
    from fesapp.wording import abort_sentence, degrees_text

    duration = seconds(s.samples, period_s)
    missed = f"  {s.missing_note}" if s.missing_note else ""
    if s.status != "complete":
        detail = degrees_text(s.abort_detail or "")
        print(
            f"trial {s.index:>2}: ABORTED   {s.abort_kind} after {duration:.2f} s: "
            f"{abort_sentence(s.abort_kind, s.abort_detail, joints=True)} ({detail}){missed}",
            flush=True,
        )
        return
    role = " (voluntary)" if s.voluntary else ""
    joints = " · ".join(_joint_text(j, s.samples) for j in s.joints)
    # a trial not learnt from (missing samples) has no error nor k of its own: the note says why
    figures = f"  RMS error vs intended movement, k: {joints or '-'}" if s.update else ""
    learnt = "  not learnt from" if s.update is None else ""
    print(
        f"trial {s.index:>2}: complete{role}  {duration:.1f} s{figures}{learnt}{missed}  "
        f"max pulse {int(s.result.pulse_us.max())} us",
        flush=True,
    )


def _summary(runner, status: str) -> None:
    from fesapp.units import rms_deg

    n_aborted = sum(t.status == "aborted" for t in runner.trials)
    head = f"summary: {len(runner.trials)} trials ({n_aborted} aborted), session {status}"
    done = [t for t in runner.trials if t.status == "complete" and t.joints and not t.voluntary]
    if done:
        last = done[-1]
        head += "; last trial " + ", ".join(
            f"{j.joint} {rms_deg(j.error_intent, last.samples):.1f}°"
            for j in last.joints
            if j.error_intent is not None
        )
    print(f"{head}; session {runner.recorder.session_id} stored", flush=True)


def coupling_line(coupling: dict) -> str:
    """The ramps' coupling calibration in one line: how far each relaxed joint moved per
    degree of each other joint (degrees per degree), or why there is none."""
    if not coupling.get("calibrated"):
        return (
            f"arm coupling: not calibrated ({coupling.get('reason')}); each joint's k holds "
            "the other joints' pull and is shown as uncertain"
        )
    names, c = coupling["joints"], coupling["theta_per_theta"]
    parts = [
        f"{names[m]} -> {names[row]} {c[row][m]:+.3f}"
        for row in range(len(names))
        for m in range(len(names))
        if m != row
    ]
    return (
        "arm coupling calibrated from the ramps (degrees a relaxed joint moved per degree of "
        "another): " + ", ".join(parts)
    )


def _ramps(runner, args: argparse.Namespace) -> str | None:
    """Each joint's stimulation ramp in turn (patient relaxed, one channel at a time), each
    redone after the logged re-arm when it aborts. Returns what ended the session, or None."""
    from fesapp.cli.session_common import recover
    from fesapp.units import deg
    from fesapp.wording import degrees_text

    for j in list(runner.joints_to_ramp):
        spec = runner.joints[j]
        for attempt in range(VOLUNTARY_ATTEMPTS):
            ramp = runner.calibrate_ramp(joint=j)
            what = f"ramp {spec.joint} (channel {spec.channel})"
            if ramp.status == "complete":
                if ramp.target_us is None:
                    print(
                        f"{what}: the target movement was not reached within the limits "
                        f"(reached {deg(ramp.reached_rad):.1f}°): the map is not calibrated",
                        flush=True,
                    )
                else:
                    print(
                        f"{what}: motor threshold {ramp.motor_threshold_us} us, target movement "
                        f"at {ramp.target_us} us; map threshold {ramp.threshold_us:.1f} us, "
                        f"gain {ramp.gain_us:.1f} us per unit input",
                        flush=True,
                    )
                break
            print(f"{what}: ABORTED   {ramp.abort_kind}: {degrees_text(ramp.abort_detail or '')}")
            if attempt == VOLUNTARY_ATTEMPTS - 1:
                return f"the {spec.joint}'s stimulation ramp aborted {VOLUNTARY_ATTEMPTS} times"
            ended_by = recover(runner, args)
            if ended_by:
                return ended_by
    return None
