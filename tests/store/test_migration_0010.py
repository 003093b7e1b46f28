"""Migration 0010 (per-joint angle windows): each channel row of a limits version may carry the
window of the joint its muscle moves. A 0009 database goes up with its limits intact and no
channel window (the version's window applies), takes versions with channel windows, refuses a
half or reversed window, and goes down (the windows dropped, every version kept) and up again.
Runs on SQLite and, with FESAPP_TEST_PG_URL, on PostgreSQL."""

from __future__ import annotations

import math

import pytest
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from fesapp.store import ChannelLimit
from fesapp.store.migrate import downgrade_engine, upgrade_engine
from fesapp.store.patients import limits_of
from tests.store.factories import SYSTEM, example_limits


def _channel_columns(engine) -> set[str]:
    return {c["name"] for c in inspect(engine).get_columns("channel_limits")}


def _windowed():
    return example_limits(
        channels=(
            ChannelLimit(1, 40.0, 300.0),
            ChannelLimit(2, 30.0, 250.0, math.radians(-10), math.radians(60)),
        )
    )


def test_0010_up_from_0009_keeps_the_limits_and_takes_channel_windows(store, therapist) -> None:
    engine = store.engine
    downgrade_engine(engine, "0009")
    assert {"angle_min_rad", "angle_max_rad"}.isdisjoint(_channel_columns(engine))
    upgrade_engine(engine)
    assert {"angle_min_rad", "angle_max_rad"} <= _channel_columns(engine)
    with store.unit_of_work(SYSTEM) as repo:
        pid = repo.get_patient_by_code("P-001").id
        old = limits_of(repo.current_limits(pid))
        assert old == example_limits()  # as stored before 0010: no channel has a window
        assert old.angle_window(2) == (-0.1, 2.2)  # the version's window
        version = repo.set_limits(pid, _windowed())
        assert version.version == 2
    with store.unit_of_work(SYSTEM) as repo:
        (first, second) = repo.limits_history(pid)
        assert [(c.angle_min_rad, c.angle_max_rad) for c in first.channels] == [(None, None)] * 2
        stored = limits_of(second)
        assert stored == _windowed()
        assert stored.angle_window(1) == (-0.1, 2.2)
        assert stored.angle_window(2) == pytest.approx((math.radians(-10), math.radians(60)))
    downgrade_engine(engine, "0009")  # down with a channel window stored
    assert "angle_min_rad" not in _channel_columns(engine)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM channel_limits")).scalar() == 4
    upgrade_engine(engine)
    with store.unit_of_work(SYSTEM) as repo:
        assert limits_of(repo.current_limits(pid)).angle_window(2) == (-0.1, 2.2)


def test_0010_refuses_half_and_reversed_channel_windows(store, therapist) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        lid = repo.current_limits(repo.get_patient_by_code("P-001").id).id
    insert = (
        "INSERT INTO channel_limits (limits_id, channel, max_current_ma, max_pulse_width_us,"
        " angle_min_rad, angle_max_rad) VALUES (:l, :c, 30, 250, :lo, :hi)"
    )
    with store.engine.begin() as conn:
        conn.execute(text(insert), {"l": lid, "c": 3, "lo": -0.2, "hi": 1.0})
        conn.execute(text(insert), {"l": lid, "c": 4, "lo": None, "hi": None})
    for channel, lo, hi in ((5, -0.2, None), (6, None, 1.0), (7, 1.0, 1.0), (8, 1.0, -0.2)):
        with pytest.raises(IntegrityError), store.engine.begin() as conn:
            conn.execute(text(insert), {"l": lid, "c": channel, "lo": lo, "hi": hi})
