"""Migration 0011 (channel joints): each channel row of a limits version may name the joint its
muscle moves. A 0010 database goes up with its limits and channel windows intact and no joint
named (the joint at the channel's place in a session, as before), takes versions naming
joints, and goes down (the names dropped, the windows and every version kept) and up again."""

from __future__ import annotations

import math

from sqlalchemy import inspect, text

from fesapp.store import ChannelLimit
from fesapp.store.migrate import downgrade_engine, upgrade_engine
from fesapp.store.patients import limits_of
from tests.store.factories import SYSTEM, example_limits

R = math.radians


def _channel_columns(engine) -> set[str]:
    return {c["name"] for c in inspect(engine).get_columns("channel_limits")}


def _windowed(joint: str | None = None):
    return example_limits(
        channels=(
            ChannelLimit(1, 40.0, 300.0),
            ChannelLimit(2, 30.0, 250.0, R(-30), R(70), joint),
        )
    )


def test_0011_up_from_0010_keeps_the_windows_and_takes_joints(store, therapist) -> None:
    engine = store.engine
    with store.unit_of_work(SYSTEM) as repo:
        pid = repo.get_patient_by_code("P-001").id
    downgrade_engine(engine, "0010")
    assert "joint" not in _channel_columns(engine)
    with engine.begin() as conn:  # a 0010 fesapp stores a version with a channel window
        lid = conn.execute(
            text("SELECT id FROM limits_versions WHERE patient_id = :p"), {"p": pid}
        ).scalar()
        conn.execute(
            text("UPDATE channel_limits SET angle_min_rad = :lo, angle_max_rad = :hi"
                 " WHERE limits_id = :l AND channel = 2"),
            {"lo": R(-30), "hi": R(70), "l": lid},
        )  # fmt: skip
    upgrade_engine(engine)
    assert "joint" in _channel_columns(engine)
    with store.unit_of_work(SYSTEM) as repo:
        old = limits_of(repo.current_limits(pid))
        assert old == _windowed()  # the window kept, no joint named
        assert old.channel_of("wrist") is None
        repo.set_limits(pid, _windowed("wrist"))
    with store.unit_of_work(SYSTEM) as repo:
        stored = limits_of(repo.current_limits(pid))
        assert stored == _windowed("wrist") and stored.channel_of("wrist") == 2
    downgrade_engine(engine, "0010")  # down with a joint named
    assert "joint" not in _channel_columns(engine)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM channel_limits")).scalar() == 4
        assert conn.execute(text("SELECT count(*) FROM limits_versions")).scalar() == 2
    upgrade_engine(engine)
    with store.unit_of_work(SYSTEM) as repo:
        back = limits_of(repo.current_limits(pid))
        assert back == _windowed()  # the window kept, the name gone
