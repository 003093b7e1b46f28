"""A channel's joint (`ChannelLimit.joint`, migration 0011): the joint that channel's muscle
moves, so the channel's angle window is that joint's. A known joint name (the session's
catalogue), each joint on at most one channel; stored with the version, a change is a new
version with an audit row; the database refuses an unknown name or a joint named twice."""

from __future__ import annotations

import json
import re

import pytest
from sqlalchemy import select, text
from sqlalchemy.exc import IntegrityError

from fesapp.store import ChannelLimit, LimitsError
from fesapp.store.limits import JOINT_NAMES, allowed_range, limit_problems
from fesapp.store.models import AuditEntry
from fesapp.store.patients import limits_of
from tests.store.factories import SYSTEM, example_limits


def _named(j1: str | None, j2: str | None):
    return example_limits(
        channels=(ChannelLimit(1, 40.0, 300.0, joint=j1), ChannelLimit(2, 30.0, 250.0, joint=j2))
    )


def test_the_store_knows_the_sessions_joints() -> None:
    from fesapp.session.joints import catalogue

    assert tuple(catalogue()) == JOINT_NAMES


def test_a_channel_names_its_joint_and_the_limits_find_it() -> None:
    limits = _named("elbow", "wrist")
    assert limits.channel(2).joint == "wrist"
    assert limits.channel_of("wrist") == 2 and limits.channel_of("elbow") == 1
    assert limits.channel_of("shoulder") is None
    flat = limits.flat()
    assert flat["channel[2].joint"] == "wrist"
    assert "channel[1].joint" in flat
    assert "channel[1].joint" not in _named(None, "wrist").flat()  # none named: no key
    assert allowed_range("channel[2].joint").startswith("shoulder, elbow, wrist, or none")


def test_an_unknown_joint_or_a_joint_on_two_channels_is_refused() -> None:
    with pytest.raises(
        LimitsError,
        match=re.escape(
            "channel 2 names the joint 'knee': a channel's joint is shoulder, elbow or wrist"
        ),
    ):
        _named("elbow", "knee")
    with pytest.raises(LimitsError, match="channel 2 names the wrist, as channel 1 does"):
        _named("wrist", "wrist")
    limits = object.__new__(type(example_limits()))
    for name, value in vars(example_limits()).items():
        object.__setattr__(limits, name, value)
    object.__setattr__(limits, "channels", (ChannelLimit(1, 40.0, 300.0, joint="hip"),))
    (problem,) = limit_problems(limits)
    assert problem.field == "channel[1].joint"


def test_a_joint_is_stored_with_its_version_and_audited(store, therapist) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        pid = repo.get_patient_by_code("P-001").id
        repo.set_limits(pid, _named(None, "wrist"))
        repo.set_limits(pid, _named("elbow", None))
    with store.unit_of_work(SYSTEM) as repo:
        *_, before, after = repo.limits_history(pid)
        assert [c.joint for c in before.channels] == [None, "wrist"]
        assert limits_of(after) == _named("elbow", None)
        rows = repo.db.scalars(
            select(AuditEntry).where(AuditEntry.field.like("channel[_].joint"))
        ).all()
        changes = [(r.field, r.old_value, r.new_value) for r in rows]
    assert changes[-2:] == [
        ("channel[1].joint", None, json.dumps("elbow")),
        ("channel[2].joint", json.dumps("wrist"), None),
    ]


def test_the_database_refuses_an_unknown_joint_or_one_named_twice(store, therapist) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        lid = repo.current_limits(repo.get_patient_by_code("P-001").id).id
    insert = (
        "INSERT INTO channel_limits (limits_id, channel, max_current_ma, max_pulse_width_us,"
        " joint) VALUES (:l, :c, 30, 250, :j)"
    )
    with store.engine.begin() as conn:
        conn.execute(text(insert), {"l": lid, "c": 3, "j": "wrist"})
        conn.execute(text(insert), {"l": lid, "c": 4, "j": None})
        conn.execute(text(insert), {"l": lid, "c": 5, "j": None})  # many channels name none
    for channel, joint in ((6, "knee"), (7, "wrist")):
        with pytest.raises(IntegrityError), store.engine.begin() as conn:
            conn.execute(text(insert), {"l": lid, "c": channel, "j": joint})
