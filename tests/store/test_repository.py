"""Repository: patients, identity, limits versions, sessions, bank, trials, events."""

from __future__ import annotations

import datetime as dt
import os
import socket

import numpy as np
import pytest

from fesapp.control.bank import grid_candidates
from fesapp.store import (
    AlreadyExists,
    EventRecord,
    InvalidData,
    LimitsError,
    NotFound,
    PermissionDenied,
    check_patient_code,
    limits_of,
)
from fesapp.store.models import SIGNAL_NAMES, Patient, Trial, TrialSignal
from tests.store.factories import SYSTEM, example_limits, make_trial, trial_signals

GRID = {"zeta": [0.7, 1.0], "omega": [5, 8], "k": [0.3], "T": [200, 320]}
CONFIG = {"task": "reach", "grid": GRID, "Q": 10, "dwell": 1, "modes": {"on_switch": "reset"}}


def _start(store, therapist):
    with store.unit_of_work(therapist) as repo:
        patient = repo.get_patient_by_code("P-001")
        session = repo.start_session(patient.id, CONFIG)
        repo.store_bank(session.id, grid_candidates(GRID))
    return session.id


def test_patients_create_get_list_search(store) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        a = repo.create_patient("P-010")
        repo.create_patient("Q-020")
        repo.set_identity(a.id, full_name="Erika Mustermann", date_of_birth=dt.date(1950, 1, 2))
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.get_patient(a.id).code == "P-010"
        assert repo.get_patient_by_code("Q-020").code == "Q-020"
        assert [p.code for p in repo.list_patients()] == ["P-010", "Q-020"]
        assert [p.code for p in repo.search_patients("p-0")] == ["P-010"]
        assert repo.search_patients("muster") == []
        assert [p.code for p in repo.search_patients("muster", include_names=True)] == ["P-010"]
        ident = repo.get_identity(a.id)
        assert ident.full_name == "Erika Mustermann" and ident.date_of_birth == dt.date(1950, 1, 2)
        with pytest.raises(AlreadyExists, match="P-010"):
            repo.create_patient("P-010")
        with pytest.raises(NotFound):
            repo.get_patient(999)
        with pytest.raises(InvalidData, match="pseudonym"):
            repo.create_patient("   ")


@pytest.mark.parametrize(
    "code",
    [
        "John Smith",
        "JohnSmith",
        "=HYPERLINK(1)",
        "+1",
        "-5",
        "@A1",
        "P 017",
        "P-017-",
        "7",
        "Müller-1",
        "P\t01",
        "a" * 31 + "1" * 2,
        "P-0\u200b17",
    ],
)
def test_patient_codes_must_be_pseudonyms(store, code: str) -> None:
    """Issue 12 item 10 / issue 14: "John Smith" was accepted as a patient code."""
    with store.unit_of_work(SYSTEM) as repo, pytest.raises(InvalidData, match=r"e\.g\. P-017"):
        repo.create_patient(code)


@pytest.mark.parametrize("code", ["P-017", "DEMO-001", "S2026.04", "ab_12", " P-1 "])
def test_pseudonym_codes_are_accepted(store, code: str) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.create_patient(code).code == code.strip()
    assert check_patient_code(code) == code.strip()


def test_error_rolls_the_whole_unit_of_work_back(store) -> None:
    with pytest.raises(AlreadyExists), store.unit_of_work(SYSTEM) as repo:
        repo.create_patient("P-1")
        repo.create_patient("P-1")
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.list_patients() == []
        assert repo.audit_entries() == []


def test_limits_are_versioned_and_validated(store) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        patient = repo.create_patient("P-1")
        assert repo.current_limits(patient.id) is None
        v1 = repo.set_limits(patient.id, example_limits())
        same = repo.set_limits(patient.id, example_limits())
        v2 = repo.set_limits(patient.id, example_limits(max_frequency_hz=30.0))
    assert (v1.version, same.id, v2.version) == (1, v1.id, 2)
    with store.unit_of_work(SYSTEM) as repo:
        current = repo.current_limits(patient.id)
        assert current.id == v2.id
        assert limits_of(current) == example_limits(max_frequency_hz=30.0)
        assert [v.version for v in repo.limits_history(patient.id)] == [1, 2]
        assert limits_of(repo.limits_history(patient.id)[0]) == example_limits()


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"max_frequency_hz": 60.0}, "frequency 60 Hz is outside the device range 1-50"),
        ({"max_frequency_hz": 0.5}, "outside the device range"),
        ({"max_pulse_width_step_us": 0.0}, "change per sample"),
        ({"angle_min_rad": 1.0, "angle_max_rad": 0.5}, "must be below"),
        ({"max_trial_s": 0.0}, "trial length must be positive"),
        ({"max_session_s": 1.0}, "at least the max trial length"),
        ({"max_trial_s": float("nan")}, "finite number"),
    ],
)
def test_limits_outside_device_ranges_are_refused(changes: dict, message: str) -> None:
    with pytest.raises(LimitsError, match=message):
        example_limits(**changes)


@pytest.mark.parametrize(
    ("channel", "message"),
    [
        ((1, 131.0, 300.0), "current 131 mA is outside the device range 0-130"),
        ((1, -1.0, 300.0), "outside the device range"),
        ((1, 40.0, 10.0), r"pulse width 10 us is outside the device range \(0, or 20-500"),
        ((1, 40.0, 501.0), "pulse width 501"),
        ((9, 40.0, 300.0), "channel 9 does not exist"),
    ],
)
def test_channel_limits_outside_device_ranges_are_refused(channel, message) -> None:
    from fesapp.store import ChannelLimit

    with pytest.raises(LimitsError, match=message):
        example_limits(channels=(ChannelLimit(*channel),))


def test_zero_pulse_width_is_a_valid_limit() -> None:
    from fesapp.store import ChannelLimit

    assert example_limits(channels=(ChannelLimit(3, 0.0, 0.0),)).channel(3).max_pulse_width_us == 0


def test_only_admins_change_limits(store, therapist) -> None:
    with store.unit_of_work(therapist) as repo:
        patient = repo.get_patient_by_code("P-001")
        with pytest.raises(PermissionDenied, match="admin"):
            repo.set_limits(patient.id, example_limits(max_frequency_hz=20.0))


def test_session_lifecycle_and_load(store, therapist) -> None:
    session_id = _start(store, therapist)
    n_bank = len(grid_candidates(GRID))
    with store.unit_of_work(therapist) as repo:
        repo.add_trial(session_id, make_trial(0, 30, bank=n_bank))
        repo.add_trial(
            session_id,
            make_trial(
                1,
                40,
                bank=n_bank,
                selected_candidate=3,
                switched=True,
                error_reference=0.5,
                error_intent=0.25,
            ),
        )
    with store.unit_of_work(therapist) as repo:
        repo.add_trial(
            session_id,
            make_trial(
                2,
                12,
                status="aborted",
                abort_reason="sensor timeout",
                events=[EventRecord("fault", {"what": "sensor timeout"}, 2, 0.12)],
            ),
        )
        repo.add_event(session_id, EventRecord("estop", {"key": "space"}))
        repo.end_session(session_id)
    with store.unit_of_work(therapist) as repo:
        loaded = repo.load_session(session_id)
        assert [s.id for s in repo.list_sessions(loaded.patient_id)] == [session_id]
    # Everything is readable after the unit of work ended.
    assert loaded.status == "completed" and loaded.ended_at is not None
    assert loaded.config == CONFIG
    assert loaded.patient.code == "P-001" and loaded.therapist.username == "tess"
    assert loaded.limits.version == 1 and len(loaded.limits.channels) == 2
    assert [(c.zeta, c.omega, c.k, c.T) for c in loaded.candidates[:2]] == [
        (0.7, 5.0, 0.3, 200),
        (0.7, 5.0, 0.3, 320),
    ]
    assert [t.trial_index for t in loaded.trials] == [0, 1, 2]
    t0, t1, t2 = loaded.trials
    assert t0.status == "complete" and t0.selected_candidate is None
    assert (t1.selected_candidate, t1.switched, t1.error_reference) == (3, True, 0.5)
    np.testing.assert_array_equal(
        t1.signal("pulse_width_us"), trial_signals(40, seed=1)["pulse_width_us"]
    )
    assert t1.signal("pulse_width_us").dtype == np.int16
    assert t1.residual.array().shape == (n_bank,)
    assert t2.status == "aborted" and t2.abort_reason == "sensor timeout" and t2.n_samples == 12
    assert [(e.kind, e.trial_index) for e in loaded.events] == [("fault", 2), ("estop", None)]
    assert loaded.trials[0].started_at.tzinfo is dt.UTC


def test_complete_trial_needs_every_signal_of_equal_length(store, therapist) -> None:
    session_id = _start(store, therapist)
    signals = trial_signals(20)
    del signals["voluntary_effort"]
    with (
        pytest.raises(InvalidData, match="needs signals voluntary_effort"),
        store.unit_of_work(therapist) as repo,
    ):
        repo.add_trial(session_id, _with(make_trial(0, 20), signals=signals))
    bad = trial_signals(20)
    bad["angle"] = bad["angle"][:-1]
    with (
        pytest.raises(InvalidData, match="same number of samples"),
        store.unit_of_work(therapist) as repo,
    ):
        repo.add_trial(session_id, _with(make_trial(0, 20), signals=bad))
    with pytest.raises(InvalidData, match="unknown signals"), store.unit_of_work(therapist) as repo:
        repo.add_trial(
            session_id, _with(make_trial(0, 20), signals={**trial_signals(20), "x": [1]})
        )
    with (
        pytest.raises(InvalidData, match="one value per candidate"),
        store.unit_of_work(therapist) as repo,
    ):
        repo.add_trial(session_id, _with(make_trial(0, 20), residual=np.zeros(3)))
    with pytest.raises(InvalidData, match="not in the bank"), store.unit_of_work(therapist) as repo:
        repo.add_trial(session_id, _with(make_trial(0, 20), selected_candidate=99))
    with store.unit_of_work(therapist) as repo:
        assert repo.list_trials(session_id) == []
        assert repo.db.query(TrialSignal).count() == 0


def test_aborted_trial_keeps_the_samples_it_has(store, therapist) -> None:
    session_id = _start(store, therapist)
    partial = {k: v[:7] for k, v in trial_signals(50).items() if k != "voluntary_effort"}
    with store.unit_of_work(therapist) as repo:
        repo.add_trial(session_id, _with(make_trial(0, 50, status="aborted"), signals=partial))
    with store.unit_of_work(therapist) as repo:
        (trial,) = repo.list_trials(session_id)
        assert trial.n_samples == 7
        assert sorted(s.name for s in trial.signals) == sorted(
            set(SIGNAL_NAMES) - {"voluntary_effort"}
        )
    with pytest.raises(InvalidData, match="abort_reason"), store.unit_of_work(therapist) as repo:
        repo.add_trial(session_id, _with(make_trial(1), status="aborted"))


def test_trial_is_atomic_with_its_signals(store, therapist) -> None:
    """A failure after the trial row was written leaves no trial and no signals."""
    session_id = _start(store, therapist)
    with pytest.raises(InvalidData, match="event kind"), store.unit_of_work(therapist) as repo:
        repo.add_trial(session_id, _with(make_trial(0), events=[EventRecord("bogus")]))
    with store.unit_of_work(therapist) as repo:
        assert repo.db.query(Trial).count() == 0
        assert repo.db.query(TrialSignal).count() == 0
        assert repo.list_events(session_id) == []


def test_session_rules(store, therapist) -> None:
    session_id = _start(store, therapist)
    with store.unit_of_work(therapist) as repo:
        repo.add_trial(session_id, make_trial(0))
        with pytest.raises(AlreadyExists, match="trial 0"):
            repo.add_trial(session_id, make_trial(0))
        with pytest.raises(AlreadyExists, match="bank"):
            repo.store_bank(session_id, grid_candidates(GRID))
        with pytest.raises(InvalidData, match="needs a reason"):
            repo.end_session(session_id, "aborted")
        repo.end_session(session_id, "aborted", "patient tired")
    with store.unit_of_work(therapist) as repo:
        with pytest.raises(InvalidData, match="not running"):
            repo.add_trial(session_id, make_trial(1))
        with pytest.raises(PermissionDenied):
            repo.__class__(repo.db, SYSTEM, repo.clock, repo.hasher).start_session(1, {})
        patient = repo.create_patient("NO-LIMITS-1")
        with pytest.raises(InvalidData, match="no safety limits"):
            repo.start_session(patient.id, CONFIG)
        with pytest.raises(InvalidData, match="JSON"):
            repo.start_session(repo.get_patient_by_code("P-001").id, {"x": object()})


def test_interrupted_sessions_are_marked_only_when_their_process_is_gone(store, therapist):
    from fesapp.store.models import TherapySession

    live = _start(store, therapist)
    dead = _start(store, therapist)
    remote = _start(store, therapist)
    legacy = _start(store, therapist)
    with store.unit_of_work(SYSTEM) as repo:
        own = repo.get_session(live)
        assert own.owner_pid == os.getpid() and own.owner_host == socket.gethostname()
        repo.db.get(TherapySession, dead).owner_pid = _dead_pid()
        repo.db.get(TherapySession, remote).owner_host = "another-host.example"
        row = repo.db.get(TherapySession, legacy)  # started before revision 0003
        row.owner_host = row.owner_pid = row.owner_start = None
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.mark_interrupted_sessions() == [dead, legacy]
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.get_session(dead).status == "interrupted"
        assert repo.get_session(live).status == repo.get_session(remote).status == "running"
        [event] = repo.list_events(dead)
        assert event.kind == "warning" and "is gone" in event.detail["detail"]
        assert "older fesapp" in repo.get_session(legacy).end_reason
        assert repo.mark_interrupted_sessions() == []


def test_a_reused_pid_is_not_the_session_owner(store, therapist) -> None:
    from fesapp.store.models import TherapySession

    session_id = _start(store, therapist)
    with store.unit_of_work(SYSTEM) as repo:
        repo.db.get(TherapySession, session_id).owner_start = "another-boot:1"
        assert repo.mark_interrupted_sessions() == [session_id]


def test_opening_the_store_marks_sessions_of_dead_processes(tmp_path) -> None:
    from fesapp.store import open_store
    from fesapp.store.models import TherapySession
    from tests.store.factories import FAST_HASHER, PASSWORD

    url = f"sqlite:///{tmp_path / 'x.db'}"
    with open_store(url, hasher=FAST_HASHER) as store:
        with store.unit_of_work(SYSTEM) as repo:
            repo.create_therapist("tess", PASSWORD, "therapist")
            repo.set_limits(repo.create_patient("P-001").id, example_limits())
        session_id = _start(store, store.authenticate("tess", PASSWORD))
        with store.unit_of_work(SYSTEM) as repo:
            repo.db.get(TherapySession, session_id).owner_pid = _dead_pid()
    with open_store(url, hasher=FAST_HASHER) as store:
        assert store.interrupted == [session_id]
        with store.unit_of_work(SYSTEM) as repo:
            assert repo.get_session(session_id).status == "interrupted"


def _dead_pid() -> int:
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _with(record, **changes):
    import dataclasses

    return dataclasses.replace(record, **changes)


def test_loading_a_session_never_reads_identity(store, therapist) -> None:
    """Reports load sessions; identifying details must not be among what they get."""
    from sqlalchemy import event

    session_id = _start(store, therapist)
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_identity(repo.get_patient_by_code("P-001").id, full_name="Erika Mustermann")
        repo.add_trial(session_id, make_trial(0))
    statements: list[str] = []
    listener = lambda *args: statements.append(args[2])  # noqa: E731 (statement text)
    event.listen(store.engine, "before_cursor_execute", listener)
    try:
        with store.unit_of_work(therapist) as repo:
            loaded = repo.load_session(session_id)
    finally:
        event.remove(store.engine, "before_cursor_execute", listener)
    assert statements and not any("patient_identities" in s for s in statements)
    assert not hasattr(loaded.patient, "identity")
    with pytest.raises(KeyError, match="no signal"):
        loaded.trials[0].signal("nonexistent")


def test_search_treats_wildcards_literally(store) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        repo.create_patient("A_1")
        repo.create_patient("AB1")
        # a code from before validation (issue 12 item 10), as it may still be in a database
        repo.db.add(Patient(code="50%", created_at=repo.now()))
        assert [p.code for p in repo.search_patients("a_")] == ["A_1"]
        assert [p.code for p in repo.search_patients("%")] == ["50%"]
        assert len(repo.search_patients("")) == 3


def test_disabled_account_cannot_start_sessions(store, therapist) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        repo.disable_therapist("tess")
    with pytest.raises(PermissionDenied, match="disabled"), store.unit_of_work(therapist) as repo:
        repo.start_session(repo.get_patient_by_code("P-001").id, CONFIG)


def test_trial_events_default_to_the_trial_index(store, therapist) -> None:
    session_id = _start(store, therapist)
    with store.unit_of_work(therapist) as repo:
        repo.add_trial(
            session_id, _with(make_trial(4), events=[EventRecord("clipped", {"channel": 1})])
        )
        (event,) = repo.list_events(session_id)
    assert (event.trial_index, event.detail) == (4, {"channel": 1})
