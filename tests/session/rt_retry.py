"""Real-time trials inside pytest on a loaded machine.

A real-time trial aborts for `sensor-timeout` when the machine cannot give its loop 10 ms
periods, and for `stimulator-timeout` when the emulated stimulator (a process on the same
machine, the mock world) answers later than the driver's 150 ms, or does not read its pty for
the driver's 100 ms write timeout (all seen at load average 8-11 on 2 cores, with other
real-time processes competing at the same priorities): on such a machine that says nothing
about what a test checks. Such a trial is retried, at most
RETRIES times, after the therapist's re-arm, and every retry is reported (a pytest warning
with the abort's detail). A timing abort the test asked for (the sensor-dropout fault, after
its injection) and every other outcome are returned for the test to assert exactly; so is the
last attempt's, whatever it was: a rig that cannot keep time at all still fails.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable

# The loop's deadline (the angle got old); the emulator's answer came late (its process starved);
# no heartbeat from the application for 0.5 s (the pytest worker, the application here, starved:
# seen in a full run). A test of the heartbeat itself checks its trial without `with_retry`.
TIMING_ABORTS = frozenset({"sensor-timeout", "stimulator-timeout", "heartbeat-lost"})
# CI (2 workers, each with its real-time process and mock world) aborted a voluntary trial for
# a 60 ms old angle three times in a row once: four retries
RETRIES = 4
REARM_TRIES = 3


class TimingRetry(UserWarning):
    """A real-time trial was retried after an abort for a timing reason."""


def with_retry(
    runner,
    attempt: Callable[[], object],
    *,
    fault_sample: int | None = None,
    retries: int = RETRIES,
    also: frozenset[str] = frozenset(),
    expected: str | None = None,
):
    """`attempt()` runs one trial and returns its TrialSummary (or a ramp's RampResult); rerun
    after a timing abort (before `fault_sample`, when the test injects a fault there; at any
    sample when it is not of the `expected` kind: a sensor timeout between the injection and
    the abort it causes, e.g. while the arm moves towards a window's edge). Returns the summary
    kept."""
    for n in range(retries + 1):
        summary = attempt()
        if n == retries:
            return summary
        other = expected is not None and summary.abort_kind != expected
        if not is_timing_abort(summary, None if other else fault_sample, also):
            return summary
        _retrying(runner, summary, n, retries)
    raise AssertionError("unreachable")


def is_timing_abort(
    summary, fault_sample: int | None = None, also: frozenset[str] = frozenset()
) -> bool:
    """Aborted for a timing reason (`also`: kinds that are one in the caller's test), and not
    at or after a fault the test injected."""
    if summary.status != "aborted":
        return False
    late_reader = summary.abort_kind == "serial-disconnect" and "Write timeout" in (
        summary.abort_detail or ""
    )  # the emulator's process did not drain the pty (an unplugged port fails at once)
    if summary.abort_kind not in TIMING_ABORTS | also and not late_reader:
        return False
    return fault_sample is None or summary.samples < fault_sample


def calibrated(runner):
    """The voluntary trial (redone after a timing abort, or after a stall left it complete but
    not learnt from: missing samples), then the configured map."""
    for n in range(RETRIES + 1):
        summary = with_retry(runner, runner.calibrate)
        assert summary.status == "complete", summary.abort_detail
        if runner.voluntary_done:
            break
        warnings.warn(
            TimingRetry(f"voluntary trial run again ({n + 1}): {summary.missing_note}"),
            stacklevel=2,
        )
    assert runner.voluntary_done, "the voluntary trial was never learnt from (missing samples)"
    runner.confirm_map("the test", "the configured map, no ramp")
    return summary


def stimulating(runner, samples: int = 100, timeout: float = 30.0) -> None:
    """Start a trial and return once it stimulates (a trial that ended before for a timing
    reason is retried; any other end fails the test)."""
    for n in range(RETRIES + 1):
        runner.start_trial()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            live = runner.live()
            if live is not None and len(live["time"]) > samples and live["pulse_us"].max() > 0:
                return
            if runner.wait(0.005):
                break
        else:
            raise AssertionError("the trial never stimulated")
        summary = runner.trials[-1]
        assert n < RETRIES and is_timing_abort(summary), f"the trial ended first: {summary}"
        _retrying(runner, summary, n, RETRIES)


def _retrying(runner, summary, n: int, retries: int) -> None:
    warnings.warn(
        TimingRetry(
            f"real-time trial retried ({n + 1} of {retries}): {summary.abort_kind} after "
            f"{getattr(summary, 'samples', '?')} samples: {summary.abort_detail}"
        ),
        stacklevel=3,
    )
    rearm(runner)


def rearm(runner, tries: int = REARM_TRIES) -> None:
    """The therapist's re-arm; pressed again (as the TUI lets them) when the devices' recovery
    itself timed out on the loaded machine (CI: INIT_CHANNEL_LIST_MODE unanswered within
    150 ms right after the abort). Any other fault, or the last try's, fails the test."""
    from drivers.errors import DeviceFault

    for n in range(tries):
        try:
            runner.rearm()
            return
        except DeviceFault as exc:
            if n == tries - 1 or "Timeout" not in str(exc):
                raise
            warnings.warn(TimingRetry(f"re-arm pressed again ({n + 1}): {exc}"), stacklevel=3)
            time.sleep(0.5)
