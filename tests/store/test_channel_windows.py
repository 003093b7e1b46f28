"""Per-joint angle windows on the channel rows of a limits version: validated like every limit
(both ends or neither, the minimum below the maximum, within half a turn, numbers), a change is
a new version with an audit row per end, and a channel without one falls back to the version's
window."""

from __future__ import annotations

import math
import re

import pytest

from fesapp.store import ChannelLimit, LimitsError
from fesapp.store.limit_check import StoredLimitProblem
from fesapp.store.limits import limit_problems
from tests.store.factories import SYSTEM, example_limits

R = math.radians


def _with_window(lo: float | None, hi: float | None, channel: int = 2):
    others = tuple(ChannelLimit(c, 40.0, 300.0) for c in (1, 2) if c != channel)
    return example_limits(channels=(*others, ChannelLimit(channel, 30.0, 250.0, lo, hi)))


def test_a_channel_window_replaces_the_versions_for_its_channel_only() -> None:
    limits = _with_window(R(-10), R(60))
    assert limits.angle_window(2) == (R(-10), R(60))
    assert limits.angle_window(1) == (-0.1, 2.2)  # no window of its own
    assert limits.angle_window(7) == (-0.1, 2.2)  # no row at all
    assert limits.angle_window() == (-0.1, 2.2)
    assert limits.angle_span() == (R(-10), 2.2)
    wide = _with_window(R(-30), R(170))  # wider than the version's is the clinician's call
    assert wide.angle_span() == (R(-30), R(170))
    flat = limits.flat()
    assert flat["channel[2].angle_min_rad"] == R(-10) and flat["channel[2].angle_max_rad"] == R(60)
    assert "channel[1].angle_min_rad" not in flat  # a channel without a window: no key


@pytest.mark.parametrize(
    ("lo", "hi", "message"),
    [
        (R(-10), None, "channel 2 joint-angle window has a minimum but no maximum: give both"),
        (None, R(60), "channel 2 joint-angle window has a maximum but no minimum: give both"),
        (R(60), R(-40), "channel 2 joint-angle window minimum 60° must be below its maximum -40°"),
        (R(30), R(30), "minimum 30° must be below its maximum 30°"),
        (R(-10), R(200), "channel 2 joint-angle window maximum 200° is beyond half a turn"),
        (R(-190), R(60), "channel 2 joint-angle window minimum -190° is beyond half a turn"),
        (float("nan"), R(60), "channel 2 joint-angle window minimum must be a finite number"),
        ("40", R(60), "channel 2 joint-angle window minimum must be a finite number, got '40'"),
    ],
)
def test_a_bad_channel_window_is_refused_naming_the_channel(lo, hi, message) -> None:
    with pytest.raises(LimitsError, match=re.escape(message)):
        _with_window(lo, hi)


def test_a_stored_bad_window_names_the_fix_in_degrees() -> None:
    limits = object.__new__(type(example_limits()))
    for name, value in vars(example_limits()).items():
        object.__setattr__(limits, name, value)
    object.__setattr__(
        limits, "channels", (ChannelLimit(1, 40.0, 300.0), ChannelLimit(2, 30.0, 250.0, 1.0, 0.5))
    )
    (problem,) = limit_problems(limits)
    assert problem.field == "channel[2].angle_window"
    fix = StoredLimitProblem("P-1", 3, problem).fix
    assert fix.startswith("fesapp patient limits P-1 --set 'channel[2].angle_window=<MIN..MAX")


def _rows(store, patient_id):
    with store.unit_of_work(SYSTEM) as repo:
        return [
            (a.field, a.old_value, a.new_value)
            for a in repo.audit_entries("patient_limits", patient_id)
        ]


def test_a_window_is_a_new_version_audited_per_end_and_cleared_the_same_way(store) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        pid = repo.create_patient("P-1").id
        repo.set_limits(pid, example_limits())
    before = len(_rows(store, pid))
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.set_limits(pid, _with_window(R(-10), R(60))).version == 2
        assert repo.set_limits(pid, _with_window(R(-10), R(60))).version == 2  # unchanged
    rows = _rows(store, pid)[before:]
    assert [r[0] for r in rows] == [
        "version", "channel[2].angle_max_rad", "channel[2].angle_min_rad"
    ]  # fmt: skip
    assert rows[1][1] is None and float(rows[1][2]) == pytest.approx(R(60))
    with store.unit_of_work(SYSTEM) as repo:  # back to the version's window: version 3
        assert repo.set_limits(pid, example_limits()).version == 3
        _, second, third = repo.limits_history(pid)
        assert [c.angle_max_rad for c in second.channels] == [None, pytest.approx(R(60))]
        assert [c.angle_max_rad for c in third.channels] == [None, None]  # versions immutable
    cleared = _rows(store, pid)[before + 3 :]
    assert [(f, new) for f, _, new in cleared[1:]] == [
        ("channel[2].angle_max_rad", None),
        ("channel[2].angle_min_rad", None),
    ]
