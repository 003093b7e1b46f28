"""Audit: every change to a patient, a limit, an account or a session leaves exactly one
audit row per changed field, written in the same transaction as the change."""

from __future__ import annotations

import datetime as dt
import json

import pytest

from fesapp.store import ChannelLimit
from fesapp.store.accounts import HASH_PLACEHOLDER
from fesapp.store.patients import IDENTITY_PLACEHOLDER
from tests.store.factories import PASSWORD, SYSTEM, example_limits


def _rows(store, entity: str, entity_id: int | None = None) -> list[tuple[str, object, object]]:
    with store.unit_of_work(SYSTEM) as repo:
        return [
            (
                a.field,
                None if a.old_value is None else json.loads(a.old_value),
                None if a.new_value is None else json.loads(a.new_value),
            )
            for a in repo.audit_entries(entity, entity_id)
        ]


def test_patient_changes(store, clock) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        patient = repo.create_patient("P-1")
    assert _rows(store, "patient", patient.id) == [("code", None, "P-1")]
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_patient_code(patient.id, "P-2")
        repo.set_patient_code(patient.id, "P-2")  # no change, no row
    assert _rows(store, "patient", patient.id)[1:] == [("code", "P-1", "P-2")]
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_identity(patient.id, full_name="Max Muster", date_of_birth=dt.date(1960, 5, 4))
        repo.set_identity(patient.id, full_name="Max Muster")  # unchanged
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_identity(patient.id, date_of_birth=None)
    rows = _rows(store, "patient_identity", patient.id)
    assert rows == [
        ("full_name", None, IDENTITY_PLACEHOLDER),
        ("date_of_birth", None, IDENTITY_PLACEHOLDER),
        ("date_of_birth", IDENTITY_PLACEHOLDER, None),
    ]
    with store.unit_of_work(SYSTEM) as repo:  # identifying details are never copied into audit
        assert all("Muster" not in (a.new_value or "") for a in repo.audit_entries())


def test_limit_changes_one_row_per_changed_field(store) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        patient = repo.create_patient("P-1")
        repo.set_limits(patient.id, example_limits())
    first = _rows(store, "patient_limits", patient.id)
    # version + 4 channel fields + 6 scalar fields, all from None
    assert len(first) == 11 and all(old is None for _, old, _ in first)
    assert ("channel[1].max_current_ma", None, 40.0) in first
    changed = example_limits(
        channels=(ChannelLimit(1, 35.0, 300.0), ChannelLimit(2, 30.0, 250.0)),
        max_trial_s=6.0,
    )
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_limits(patient.id, changed)
    assert _rows(store, "patient_limits", patient.id)[11:] == [
        ("version", 1, 2),
        ("channel[1].max_current_ma", 40.0, 35.0),
        ("max_trial_s", 8.0, 6.0),
    ]
    with store.unit_of_work(SYSTEM) as repo:  # dropping a channel is a change of its fields
        repo.set_limits(
            patient.id, example_limits(channels=(ChannelLimit(1, 35.0, 300.0),), max_trial_s=6.0)
        )
    assert _rows(store, "patient_limits", patient.id)[14:] == [
        ("version", 2, 3),
        ("channel[2].max_current_ma", 30.0, None),
        ("channel[2].max_pulse_width_us", 250.0, None),
    ]


def test_account_changes(store, clock) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        t = repo.create_therapist("ann", PASSWORD, "therapist")
    assert sorted(_rows(store, "therapist", t.id)) == [
        ("active", None, True),
        ("failed_logins", None, 0),
        ("password_hash", None, HASH_PLACEHOLDER),
        ("role", None, "therapist"),
        ("username", None, "ann"),
    ]
    with store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist("root", PASSWORD, "admin")  # so ann is not the last admin
        repo.set_role("ann", "admin")
        repo.disable_therapist("ann")
        repo.set_active("ann", False)  # unchanged
        repo.set_password("ann", "another long password")
    assert _rows(store, "therapist", t.id)[5:] == [
        ("role", "therapist", "admin"),
        ("active", True, False),
        ("password_hash", HASH_PLACEHOLDER, HASH_PLACEHOLDER),
    ]
    with store.unit_of_work(SYSTEM) as repo:
        entries = repo.audit_entries("therapist", t.id)
        assert all(e.actor == "system:test" and e.at == clock() for e in entries)
        assert all("$argon2" not in (e.old_value or "") + (e.new_value or "") for e in entries)


def test_failed_login_is_audited_once_per_field(store) -> None:
    from fesapp.store import WrongPassword

    with store.unit_of_work(SYSTEM) as repo:
        t = repo.create_therapist("ann", PASSWORD, "therapist")
    with pytest.raises(WrongPassword):
        store.authenticate("ann", "wrong password!")
    assert _rows(store, "therapist", t.id)[5:] == [("failed_logins", 0, 1)]
    store.authenticate("ann", PASSWORD)
    assert _rows(store, "therapist", t.id)[6:] == [("failed_logins", 1, 0)]


def test_session_start_and_end(store, therapist) -> None:
    with store.unit_of_work(therapist) as repo:
        session = repo.start_session(repo.get_patient_by_code("P-001").id, {"task": "reach"})
    assert sorted(f for f, _, _ in _rows(store, "session", session.id)) == [
        "limits_id",
        "patient_id",
        "started_at",
        "status",
        "therapist_id",
    ]
    with store.unit_of_work(therapist) as repo:
        repo.end_session(session.id, "aborted", "fatigue")
    rows = _rows(store, "session", session.id)[5:]
    assert [(f, o) for f, o, _ in rows] == [
        ("end_reason", None),
        ("ended_at", None),
        ("status", "running"),
    ]
    assert rows[2][2] == "aborted"
    with store.unit_of_work(therapist) as repo:
        assert {e.actor for e in repo.audit_entries("session", session.id)} == {"tess"}


def test_audit_rolls_back_with_the_change(store) -> None:
    with pytest.raises(RuntimeError), store.unit_of_work(SYSTEM) as repo:
        repo.create_patient("P-1")
        raise RuntimeError("crash after the change")
    assert _rows(store, "patient") == []
