"""What the headless session commands share (`fesapp session`, single- and multi-joint): the
options they check alike and the logged automatic re-arm after a safe stop. Its own module
so that the multi-joint command (`session_joints`) does not import the single-joint one."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from fesapp.errors import UsageError

# A session is about 40 trials (the paper's schedule); the patient's maximum session length
# bounds it further. A mistyped 10**20 would otherwise run (and store) forever.
MAX_TRIALS = 1000


def session_options(args: argparse.Namespace) -> tuple[list, Any, float]:
    """The options every headless session checks alike (single- and multi-joint): the
    injected faults, the dwell and the sensor's staleness limit [s]; UsageError naming the
    option that is wrong."""
    from fesapp.session.faults import FaultSpec
    from fesapp.session.settings import SENSOR_STALE_DEFAULT_S, validate_sensor_stale
    from fesapp.session.setup import SessionConfig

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
        if not 1 <= dwell <= MAX_TRIALS:
            raise UsageError(f"--dwell must be 1 to {MAX_TRIALS} trials or 'auto', got {dwell}")
    stale_ms = args.sensor_stale_ms
    stale_s = SENSOR_STALE_DEFAULT_S if stale_ms is None else stale_ms / 1e3
    try:
        validate_sensor_stale(stale_s, SessionConfig.Ts)
    except ValueError as exc:
        raise UsageError(f"--sensor-stale-ms: {exc}") from None
    return specs, dwell, stale_s


def refuse_unreachable(specs: list, config: Any, trials: int) -> None:
    """Faults that can never happen are refused, not silently ignored. Trial indices run to
    --trials, plus one redo of the voluntary trial per fault that aborts it."""
    for spec in specs:
        why = spec.unreachable(config.N * config.Ts, trials + len(specs))
        if why:
            raise UsageError(why)


def warn_pending_faults(runner: Any) -> None:
    """A warning on stderr for each injected fault whose trial never ran to its time."""
    if runner.fault_plan is not None:
        for spec in runner.fault_plan.pending():
            print(
                f"warning: fault {spec.kind}@{spec.trial}:{spec.seconds:g} never happened "
                "(its trial did not run to that time)",
                file=sys.stderr,
            )


def recover(runner: Any, args: argparse.Namespace) -> str | None:
    """After a safe stop: the logged automatic re-arm (None), or why the session ends
    (--on-fault end, a failed re-arm)."""
    if args.on_fault == "end":
        print("safe stop: ending the session (--on-fault end)")
        return "a fault ended the session (--on-fault end)"
    pause = runner.settings.rearm_pause_s
    print(f"safe stop: automatic re-arm after {pause:g} s (logged)")
    if args.realtime:
        time.sleep(pause)
    try:
        runner.rearm(who="headless automatic re-arm")
    except Exception as exc:
        print(f"re-arm failed ({exc}): ending the session")
        return f"re-arm failed: {exc}"
    return None
