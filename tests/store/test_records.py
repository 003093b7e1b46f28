"""The clinical record: comfort ratings and their limit, the session chart, archive, export audit.

Every new field must leave an audit row (who, which field, old and new value)."""

from __future__ import annotations

import json

import pytest

from fesapp.control.bank import grid_candidates
from fesapp.store import InvalidData, NotFound, PermissionDenied
from fesapp.store.models import DEFAULT_COMFORT_LIMIT
from tests.store.factories import PASSWORD, SYSTEM, make_trial

GRID = {"zeta": [0.7], "omega": [5, 8], "k": [0.3], "T": [200]}


def _session_with_trials(store, therapist, n: int = 2) -> int:
    with store.unit_of_work(therapist) as repo:
        patient = repo.get_patient_by_code("P-001")
        session = repo.start_session(patient.id, {"task": "reach"})
        repo.store_bank(session.id, grid_candidates(GRID))
        for i in range(n):
            repo.add_trial(session.id, make_trial(i, bank=2))
    return session.id


def _fields(repo, entity: str, entity_id: int) -> dict[str, tuple]:
    return {
        a.field: (a.actor, a.old_value, a.new_value) for a in repo.audit_entries(entity, entity_id)
    }


def test_rating_is_stored_and_audited(store, therapist) -> None:
    sid = _session_with_trials(store, therapist)
    with store.unit_of_work(therapist) as repo:
        outcome = repo.rate_trial(sid, 1, 3, "  tingling  ")
    assert (outcome.rating, outcome.note, outcome.at_limit) == (3, "tingling", False)
    assert outcome.comfort_limit == DEFAULT_COMFORT_LIMIT
    with store.unit_of_work(therapist) as repo:
        [row] = repo.list_ratings(sid)
        assert (row.trial_index, row.rating, row.note) == (1, 3, "tingling")
        audit = _fields(repo, "trial_rating", row.id)
        assert audit["rating"] == ("tess", None, "3")
        assert audit["note"] == ("tess", None, json.dumps("tingling"))
        assert audit["trial_index"][2] == "1" and audit["session_id"][2] == str(sid)
        assert [e.kind for e in repo.list_events(sid)] == []
        repo.rate_trial(sid, 1, 4, "tingling")  # a correction: only the rating changed
    with store.unit_of_work(therapist) as repo:
        changes = [a for a in repo.audit_entries("trial_rating", row.id) if a.old_value]
        assert [(a.field, a.old_value, a.new_value) for a in changes] == [("rating", "3", "4")]


def test_skipped_rating_and_note_only(store, therapist) -> None:
    sid = _session_with_trials(store, therapist)
    with store.unit_of_work(therapist) as repo:
        out = repo.rate_trial(sid, 0, None, "patient distracted")
    assert out.rating is None and not out.at_limit
    with store.unit_of_work(therapist) as repo:
        [row] = repo.list_ratings(sid)
        assert row.rating is None and row.note == "patient distracted"


@pytest.mark.parametrize("bad", [-1, 11, 2.5, True, "7"])
def test_bad_ratings_are_refused(store, therapist, bad) -> None:
    sid = _session_with_trials(store, therapist)
    with pytest.raises(InvalidData, match="0-10"), store.unit_of_work(therapist) as repo:
        repo.rate_trial(sid, 1, bad)


def test_rating_of_a_trial_that_does_not_exist(store, therapist) -> None:
    sid = _session_with_trials(store, therapist, n=1)
    with pytest.raises(NotFound, match="no trial 5"), store.unit_of_work(therapist) as repo:
        repo.rate_trial(sid, 5, 2)


def test_rating_at_the_limit_stores_a_warning_and_the_decision(store, therapist) -> None:
    sid = _session_with_trials(store, therapist)
    with store.unit_of_work(therapist) as repo:
        patient = repo.get_patient_by_code("P-001")
        repo.set_comfort_limit(patient.id, 5)
    with store.unit_of_work(therapist) as repo:
        assert not repo.rate_trial(sid, 0, 4).at_limit
        out = repo.rate_trial(sid, 1, 5)
        assert out.at_limit and out.comfort_limit == 5
        repo.record_comfort_decision(sid, 1, go_on=False)
    with store.unit_of_work(therapist) as repo:
        events = repo.list_events(sid)
        assert [(e.kind, e.trial_index) for e in events] == [("warning", 1), ("note", 1)]
        assert events[0].detail == {
            "what": "comfort limit reached",
            "rating": 5,
            "comfort_limit": 5,
        }
        assert events[1].detail["decision"] == "end session"
        assert _fields(repo, "patient", patient.id)["comfort_limit"] == ("tess", "7", "5")


def test_session_record_fields_each_audited(store, therapist) -> None:
    sid = _session_with_trials(store, therapist, n=1)
    start = {
        "channel": 1,
        "muscle": "triceps brachii",
        "side": "left",
        "electrode_size": "5x5 cm",
        "positions": "motor point, 3 cm proximal to the olecranon",
        "skin_before": "intact",
    }
    with store.unit_of_work(therapist) as repo:
        repo.save_session_record(sid, **start)
    with store.unit_of_work(therapist) as repo:
        repo.save_session_record(
            sid, skin_after="redness", skin_after_note="fades in 10 min", notes="good effort"
        )
    with store.unit_of_work(therapist) as repo:
        row = repo.get_session_record(sid)
        assert row is not None and row.side == "left" and row.skin_after == "redness"
        audit = _fields(repo, "session_record", sid)
        expected = {**start, "skin_after": "redness", "skin_after_note": "fades in 10 min"}
        expected["notes"] = "good effort"
        assert set(audit) == set(expected)
        for field, value in expected.items():
            assert audit[field] == ("tess", None, json.dumps(value)), field
        repo.save_session_record(sid, side="right")
    with store.unit_of_work(therapist) as repo:
        last = repo.audit_entries("session_record", sid)[-1]
        assert (last.field, last.old_value, last.new_value) == ("side", '"left"', '"right"')


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"side": "middle"}, "side must be left or right"),
        ({"skin_before": "fine"}, "skin before must be one of intact"),
        ({"channel": 9}, "channel must be 1-8"),
        ({"muscle": "x" * 65}, "longer than 64"),
        ({"colour": "red"}, "unknown session record fields"),
    ],
)
def test_bad_session_record_fields(store, therapist, fields, message) -> None:
    sid = _session_with_trials(store, therapist, n=1)
    with pytest.raises(InvalidData, match=message), store.unit_of_work(therapist) as repo:
        repo.save_session_record(sid, **fields)


def test_archive_hides_keeps_and_an_admin_restores(store, therapist) -> None:
    sid = _session_with_trials(store, therapist, n=1)
    with store.unit_of_work(therapist) as repo:
        patient = repo.get_patient_by_code("P-001")
        repo.archive_patient(patient.id)
    with store.unit_of_work(therapist) as repo:
        assert repo.list_patients() == [] and repo.search_patients("P-") == []
        assert [p.code for p in repo.list_patients(include_archived=True)] == ["P-001"]
        assert repo.get_session(sid).patient_id == patient.id  # nothing deleted
        with pytest.raises(PermissionDenied, match="archived"):
            repo.open_patient(patient.id)
        with pytest.raises(PermissionDenied, match="only an admin"):
            repo.restore_patient(patient.id)
        with pytest.raises(InvalidData, match="archived; an admin must restore it"):
            repo.start_session(patient.id, {"task": "reach"})
    with store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist("ada", PASSWORD, "admin")
    admin = store.authenticate("ada", PASSWORD)
    with store.unit_of_work(admin) as repo:
        assert [p.code for p in repo.archived_patients()] == ["P-001"]
        repo.restore_patient(patient.id)
    with store.unit_of_work(therapist) as repo:
        assert [p.code for p in repo.list_patients()] == ["P-001"]
        rows = [a for a in repo.audit_entries("patient", patient.id) if a.field == "archived_at"]
        assert [(a.actor, a.old_value is None, a.new_value is None) for a in rows] == [
            ("tess", True, False),
            ("ada", False, True),
        ]


def test_export_audit_row(store, therapist, tmp_path) -> None:
    sid = _session_with_trials(store, therapist, n=1)
    with store.unit_of_work(therapist) as repo:
        repo.record_export("session", sid, "json", tmp_path, [tmp_path / f"session-{sid}.json"])
    with store.unit_of_work(therapist) as repo:
        [row] = repo.audit_entries("export", sid)
        assert (row.actor, row.field) == ("tess", "session_report")
        value = json.loads(row.new_value)
        assert value == {
            "format": "json",
            "out_dir": str(tmp_path.resolve()),
            "files": [f"session-{sid}.json"],
        }
