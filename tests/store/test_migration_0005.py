"""Migration 0005 (the patient's own effort k per trial, check-trial assistance): old trials stay
valid with no k, the columns go down and come back, and the store keeps and checks the values."""

from __future__ import annotations

import pytest
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from fesapp.store import InvalidData
from fesapp.store.migrate import downgrade_engine, upgrade_engine
from tests.store.factories import make_trial

NEW = {"k_shown", "k_se", "k_uncertain", "k_measured_trial", "check_trial", "assistance"}


def _trial_columns(engine) -> set[str]:
    return {c["name"] for c in inspect(engine).get_columns("trials")}


def test_0005_up_from_0004_keeps_old_trials_without_a_k_and_down_drops_it(store, therapist) -> None:
    engine = store.engine
    with store.unit_of_work(therapist) as repo:
        session = repo.start_session(repo.get_patient_by_code("P-001").id, {"task": "reach"})
        sid = session.id
    downgrade_engine(engine, "0004")
    assert NEW.isdisjoint(_trial_columns(engine))
    with engine.begin() as conn:  # a trial written by a 0004 fesapp
        conn.execute(
            text(
                "INSERT INTO trials (session_id, trial_index, status, switched, error_intent,"
                " n_samples, started_at, ended_at) VALUES (:s, 0, 'complete', false, 0.5, 3,"
                " '2026-03-02 09:00:00', '2026-03-02 09:00:04')"
            ),
            {"s": sid},
        )
    upgrade_engine(engine)
    assert _trial_columns(engine) >= NEW
    with store.unit_of_work(therapist) as repo:
        (old,) = repo.list_trials(sid)
        assert (old.error_intent, old.k_shown, old.k_uncertain, old.assistance) == (
            0.5,
            None,
            None,
            None,
        )
        repo.add_trial(
            sid,
            make_trial(
                1,
                20,
                k_shown=0.3,
                k_se=0.01,
                k_uncertain=False,
                k_measured_trial=1,
                check_trial=True,
                assistance=0.7,
            ),
        )
    with store.unit_of_work(therapist) as repo:
        new = repo.list_trials(sid)[1]
        assert (new.k_shown, new.k_se, new.k_uncertain, new.k_measured_trial) == (
            0.3,
            0.01,
            False,
            1,
        )
        assert (new.check_trial, new.assistance) == (True, 0.7)
    downgrade_engine(engine, "0004")  # down with data in the new columns
    assert NEW.isdisjoint(_trial_columns(engine))
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM trials")).scalar() == 2
    upgrade_engine(engine)
    with store.unit_of_work(therapist) as repo:
        assert [t.k_shown for t in repo.list_trials(sid)] == [None, None]


def test_0005_refuses_an_assistance_outside_0_to_1_in_the_database(store, therapist) -> None:
    with store.unit_of_work(therapist) as repo:
        sid = repo.start_session(repo.get_patient_by_code("P-001").id, {"task": "reach"}).id
        repo.add_trial(sid, make_trial(0, 5))
    with pytest.raises(IntegrityError), store.engine.begin() as conn:
        conn.execute(text("UPDATE trials SET assistance = 1.5"))


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"k_shown": float("nan")}, "k_shown must be finite"),
        ({"k_se": -0.1}, "cannot be negative"),
        ({"assistance": 1.2}, "assistance must be a fraction"),
        ({"k_uncertain": "no"}, "k_uncertain must be true, false or None"),
        ({"k_measured_trial": -1}, "k_measured_trial must be a trial index"),
    ],
)
def test_add_trial_refuses_effort_values_that_mean_nothing(
    store, therapist, fields: dict, message: str
) -> None:
    with store.unit_of_work(therapist) as repo:
        sid = repo.start_session(repo.get_patient_by_code("P-001").id, {"task": "reach"}).id
    with pytest.raises(InvalidData, match=message), store.unit_of_work(therapist) as repo:
        repo.add_trial(sid, make_trial(0, 5, **fields))
