"""Issue 24.1: sample k is time k T, always. A deadline the loop missed is a missing sample
(angle NaN, the input the stimulator kept delivering), never a shift of the later samples; a
trial with more than a short interpolated gap is not learnt from and shows no k."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fesapp.session import faults
from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.trial.missing import (
    INTERPOLATED,
    MAX_FILL_GAP,
    NOT_USED,
    USED,
    assess,
    gaps,
    interpolate,
)
from fesapp.session.trial.schedule import PeriodicSchedule

T = 0.01


class JumpClock:
    """The real clock's path of the schedule on a clock the test moves (no sleeping)."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def test_a_stalled_schedule_names_the_deadline_it_woke_for_and_counts_the_skipped():
    clock = JumpClock()
    sched = PeriodicSchedule(clock, T)
    clock.t = 0.01
    assert sched.next_sample() == (1, 0.01)
    clock.t = 0.01 + 0.12  # a 120 ms stall after sample 1
    k, woke = sched.next_sample()
    assert (k, woke) == (13, pytest.approx(0.13))  # deadlines 2..12 missed
    assert sched.overruns == 11 and sched.deadline(k) == pytest.approx(0.13)
    clock.t = 0.14
    assert sched.next_sample()[0] == 14  # and on time again
    clock.t = 0.14 + 0.035  # a stall after waking for 14, before its reading
    assert sched.catch_up(clock.t) == 17 and sched.overruns == 14
    sched.restart(1.0)
    assert (sched.k, sched.deadline()) == (0, 1.0)


def test_the_simulated_schedule_skips_when_simulated_time_went_on_without_the_loop():
    from drivers.base import ManualClock

    clock = ManualClock()
    seen = []
    sched = PeriodicSchedule(clock, T, on_advance=seen.append)
    assert sched.next_sample() == (1, 0.01) and seen == [0.01]
    clock.advance(0.05)  # the world moved five periods while the loop was held up
    k, woke = sched.next_sample()
    assert k == 6 and woke == pytest.approx(0.06) and len(seen) == 1


def test_the_policy_interpolates_short_interior_gaps_and_refuses_the_rest():
    m = np.zeros(400, dtype=bool)
    assert assess(m, T).use == USED and assess(m, T).sentence() == ""
    m[100] = True  # one sample
    one = assess(m, T)
    assert (one.count, one.longest_gap, one.use) == (1, 1, INTERPOLATED)
    assert one.sentence() == "1 sample missed (a 10 ms stall); interpolated"
    y = np.linspace(0, 1, 400)[:, None].copy()
    measured = y.copy()
    y[100] = np.nan
    np.testing.assert_allclose(interpolate(y, m), measured)  # linear between the neighbours
    m[200 : 200 + MAX_FILL_GAP] = True
    assert assess(m, T).use == INTERPOLATED and gaps(m) == [(100, 1), (200, 2)]
    m[300:303] = True  # a gap longer than the bound
    s = assess(m, T)
    assert (s.count, s.longest_gap, s.use) == (6, 3, NOT_USED)
    assert s.sentence() == "6 samples missed (a 30 ms stall); not used for learning"
    end = np.zeros(400, dtype=bool)
    end[-1] = True  # no measured sample after it: never extrapolated
    assert assess(end, T).use == NOT_USED
    many = np.zeros(400, dtype=bool)
    many[[50, 100, 150, 200, 250]] = True  # five single gaps: more than the total allowed
    assert assess(many, T).use == NOT_USED


def _session(make_runner, stall_trial: int):
    runner = make_runner()
    runner.fault_plan = FaultPlan(
        [FaultSpec("loop-stall", stall_trial, 1.5)], runner.settings.period_s
    )
    runner.calibrate()
    runner.confirm_map("test", "the configured map")
    return runner


def test_a_stall_mid_trial_leaves_missing_samples_and_the_trial_is_not_learnt_from(
    make_runner, demo, tmp_path
):
    store, actor, _ = demo
    runner = _session(make_runner, stall_trial=2)
    first = runner.run_trial()
    engine_trials, planned = runner.engine.trial, runner.engine.next_input().copy()
    s = runner.run_trial()  # 120 ms stall at 1.5 s
    r = s.result
    N = runner.engine.config.N
    assert s.status == "complete" and r.samples == N  # N samples of time, never later
    np.testing.assert_allclose(r.time, np.arange(N) * runner.settings.period_s, atol=1e-9)
    idx = np.flatnonzero(r.missing)
    assert list(idx) == list(range(150, 162)) and r.missing_samples == 12
    assert np.isnan(r.angle[idx]).all() and not np.isnan(r.angle[~r.missing]).any()
    # the device kept the last pulse width for the missing period: recorded as applied
    assert (r.pulse_us[idx] == r.pulse_us[149]).all()
    np.testing.assert_array_equal(r.u_applied[idx], np.repeat(r.u_applied[[149]], 12, axis=0))
    # not used for learning or identification: no update, no k, the plan repeats
    assert s.update is None and runner.engine.trial == engine_trials
    assert s.missing_note == "12 samples missed (a 120 ms stall); not used for learning"
    np.testing.assert_allclose(runner.engine.next_input(), planned)
    after = runner.run_trial()
    assert after.update is not None and after.update.trial == engine_trials + 1
    assert after.k_measured_on != s.index
    runner.end()
    with store.unit_of_work(actor) as repo:
        trials = repo.list_trials(runner.recorder.session_id)
        stored = trials[s.index]
        assert (stored.missing_samples, stored.missing_gap_ms) == (12, pytest.approx(120.0))
        assert stored.k_shown is None and stored.selected_candidate is None
        assert np.isnan(stored.signal("angle")[idx]).all()
        assert trials[first.index].missing_samples == 0
    from fesapp.report import export_session

    export_session(store, actor, runner.recorder.session_id, "json", tmp_path)
    doc = json.loads(next(tmp_path.glob("session-*.json")).read_text())
    t = doc["trials"][s.index]
    assert t["missing_samples"] == 12 and t["missing_gap_ms"] == pytest.approx(120.0)
    assert t["missing_samples_note"] == s.missing_note
    angles = t["signals"]["angle"]["values"]
    assert all(angles[i][0] is None for i in idx) and angles[149][0] is not None
    assert doc["trials"][first.index]["missing_samples"] == 0


def test_a_two_sample_gap_is_interpolated_and_learnt_from(make_runner, monkeypatch):
    monkeypatch.setattr(faults, "STALL_S", 0.02)
    runner = _session(make_runner, stall_trial=2)
    runner.run_trial()
    before = runner.engine.trial
    s = runner.run_trial()
    assert s.result.missing_samples == 2 and list(np.flatnonzero(s.result.missing)) == [150, 151]
    assert s.missing.use == INTERPOLATED and s.update is not None
    assert runner.engine.trial == before + 1
    assert s.missing_note == "2 samples missed (a 20 ms stall); interpolated"
    assert np.isnan(s.result.angle[150:152]).all()  # the record keeps what was measured


def test_a_fault_due_in_a_missed_sample_still_happens(make_runner):
    runner = make_runner()
    runner.fault_plan = FaultPlan(
        [FaultSpec("loop-stall", 1, 1.0), FaultSpec("estop", 1, 1.05)], runner.settings.period_s
    )
    runner.calibrate()
    runner.confirm_map("test")
    s = runner.run_trial()
    assert s.status == "aborted" and s.abort_kind == "estop"
    assert s.result.missing_samples == 12
    assert s.missing_note == "12 samples missed (a 120 ms stall)"  # aborted: nothing to learn


def test_the_live_table_carries_missing_samples_as_nan():
    from multiprocessing import RawArray

    from fesapp.session.realtime.live_table import SIZE, LiveTable

    table = LiveTable(RawArray("d", SIZE))
    table.begin(7, 1)
    table.write(0, 0.0, 0.1, [0.0], [0.5], [100])
    table.write(1, 0.01, np.full(1, np.nan), [0.0], [0.5], [100])
    out = table.read(7)
    assert np.isnan(out["angle"][1, 0]) and out["pulse_us"][1, 0] == 100


def test_a_check_trial_with_a_short_gap_is_not_interpolated_it_measures_k():
    # issue 24: a k is never measured on a trial with missing samples; a check trial teaches
    # k and nothing else, so the gap an ordinary trial would fill leaves it unused
    from types import SimpleNamespace

    from fesapp.session.runner import _is_check
    from fesapp.session.trial.missing import INTERPOLATED, NOT_USED, assess

    gap = np.zeros(400, dtype=bool)
    gap[150:152] = True
    assert assess(gap, 0.01).use == INTERPOLATED
    assert assess(gap, 0.01, measures_k=True).use == NOT_USED
    assert assess(np.zeros(400, dtype=bool), 0.01, measures_k=True).count == 0

    def update(check):
        return SimpleNamespace(clinical=SimpleNamespace(next_check=check))

    assert _is_check(update(True)) and not _is_check(update(False)) and not _is_check(None)
    assert _is_check(SimpleNamespace(clinical=None, joints=(update(False), update(True))))
    assert not _is_check(SimpleNamespace(clinical=None, joints=(update(False),)))
