"""Session statuses are defined once (issue 14 item 4)."""

from __future__ import annotations

from fesapp.store import statuses
from fesapp.store.models import SESSION_STATUSES, TherapySession


def test_one_definition_used_by_the_model() -> None:
    assert SESSION_STATUSES is statuses.SESSION_STATUSES
    [check] = [c for c in TherapySession.__table__.constraints if str(c.name).endswith("status")]
    for status in statuses.SESSION_STATUSES:
        assert repr(status) in str(check.sqltext)


def test_end_status_and_describe() -> None:
    assert statuses.end_status(ended_by_fault=False) == "completed"
    assert statuses.end_status(ended_by_fault=True) == "aborted"
    assert statuses.describe("completed", 10, 2) == "completed, 2 of 10 trials aborted"
    assert statuses.describe("completed", 1, 0) == "completed, 1 trial"
