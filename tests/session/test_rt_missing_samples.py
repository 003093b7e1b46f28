"""Issue 24.1 on the real clock: a 120 ms stall of the loop thread in the real-time process
(the `loop-stall` fault: a sleep in the loop, as other real-time work on the host does) leaves
missing samples, never a shift: the trial still covers N samples of time, the later samples sit
on their deadlines, and the trial is not learnt from."""

from __future__ import annotations

import numpy as np
import pytest

from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.realtime.client import RemoteRig
from tests.session.rt_retry import calibrated, with_retry

pytestmark = pytest.mark.rt  # real clock: starts the real-time process

PERIOD = 0.01
STALL_AT_S = 1.5


def test_a_host_stall_in_the_real_time_process_is_missing_samples_not_a_shift(make_runner):
    runner = make_runner(realtime=True)
    assert isinstance(runner.rig, RemoteRig)
    calibrated(runner)
    before = runner.engine.trial

    def attempt():
        index = runner.next_trial_index
        runner.fault_plan = FaultPlan([FaultSpec("loop-stall", index, STALL_AT_S)], PERIOD)
        return runner.run_trial()

    s = with_retry(runner, attempt, fault_sample=round(STALL_AT_S / PERIOD))
    r = s.result
    N = runner.engine.config.N
    assert s.status == "complete" and r.samples == N, s.abort_detail
    assert r.time[-1] < N * PERIOD + 0.05  # ends after N samples of time, not 120 ms later
    idx = np.flatnonzero(r.missing)
    # the 120 ms sleep starts at sample 150: 11-13 deadlines missed, in one run, from there.
    # A loaded machine stalls the process too: those are missing samples of their own (never
    # a shift, checked below), before or after the injected run, which may also grow by one
    # or two periods of being scheduled late.
    assert r.missing[150], idx
    run = int(np.argmin(r.missing[150:]))  # the run's length: up to the first measured sample
    assert 11 <= run <= 16, idx
    assert np.isnan(r.angle[idx]).all() and not np.isnan(r.angle[~r.missing]).any()
    measured = ~r.missing
    late = r.time[measured] - np.arange(N)[measured] * PERIOD  # each sample on its deadline
    assert late.max() < PERIOD, late.max()
    assert s.update is None and runner.engine.trial == before  # not learnt from, no k
    assert s.missing_note.endswith("ms stall); not used for learning")
