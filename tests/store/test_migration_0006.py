"""Migration 0006 (the stimulation's effectiveness g per trial): old trials stay valid without
it, the column goes down and comes back, and the store keeps and checks the value."""

from __future__ import annotations

import pytest
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from fesapp.store import InvalidData
from fesapp.store.migrate import downgrade_engine, upgrade_engine
from tests.store.factories import make_trial


def _trial_columns(engine) -> set[str]:
    return {c["name"] for c in inspect(engine).get_columns("trials")}


def _session(store, therapist) -> int:
    with store.unit_of_work(therapist) as repo:
        return repo.start_session(repo.get_patient_by_code("P-001").id, {"task": "reach"}).id


def test_0006_up_from_0005_keeps_old_trials_without_g_and_down_drops_it(store, therapist) -> None:
    engine = store.engine
    sid = _session(store, therapist)
    downgrade_engine(engine, "0005")
    assert "stim_effect" not in _trial_columns(engine)
    with engine.begin() as conn:  # a trial written by a 0005 fesapp
        conn.execute(
            text(
                "INSERT INTO trials (session_id, trial_index, status, switched, error_intent,"
                " n_samples, started_at, ended_at, k_shown) VALUES (:s, 0, 'complete', false,"
                " 0.5, 3, '2026-03-02 09:00:00', '2026-03-02 09:00:04', 0.4)"
            ),
            {"s": sid},
        )
    upgrade_engine(engine)
    assert "stim_effect" in _trial_columns(engine)
    with store.unit_of_work(therapist) as repo:
        (old,) = repo.list_trials(sid)
        assert (old.k_shown, old.stim_effect) == (0.4, None)
        repo.add_trial(sid, make_trial(1, 20, k_shown=0.3, stim_effect=0.97))
    with store.unit_of_work(therapist) as repo:
        assert repo.list_trials(sid)[1].stim_effect == 0.97
    downgrade_engine(engine, "0005")  # down with data in the new column
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM trials")).scalar() == 2
    upgrade_engine(engine)
    with store.unit_of_work(therapist) as repo:
        assert [t.stim_effect for t in repo.list_trials(sid)] == [None, None]


def test_0006_refuses_a_stimulation_effect_that_is_not_positive(store, therapist) -> None:
    sid = _session(store, therapist)
    with store.unit_of_work(therapist) as repo:
        repo.add_trial(sid, make_trial(0, 5))
    with pytest.raises(IntegrityError), store.engine.begin() as conn:
        conn.execute(text("UPDATE trials SET stim_effect = 0"))
    for bad, message in ((-0.2, "must be positive"), (float("inf"), "must be finite")):
        with pytest.raises(InvalidData, match=message), store.unit_of_work(therapist) as repo:
            repo.add_trial(sid, make_trial(1, 5, stim_effect=bad))
