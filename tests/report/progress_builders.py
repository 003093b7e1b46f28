"""A patient with three fixed sessions on three dates, ratings and charts, via the repository.

Signals are those of `builders.signals` (arithmetic only), so the golden progress export is the
same on every IEEE-754 machine."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fesapp.store import Actor, Store, TrialRecord, open_store
from tests.report.builders import BANK, CODE, IDENTITY_NAME, THERAPIST, TS, Candidate, signals
from tests.store.factories import FAST_HASHER, PASSWORD, SYSTEM, ManualUTC, example_limits

CONFIG = {
    "task": {"N": 60, "Ts": TS},
    "grid": {"zeta": [0.7, 1.0], "omega": [5.0, 8.0], "k": [0.3, 0.5], "T": [40, 50]},
    "stimulation": {"channels": [1, 2], "frequency_hz": 25.0},
}
DAYS = (1, 3, 8)  # March 2026
RATINGS = {  # session number -> [(trial, rating, note)]
    0: [(1, 2, None), (2, 3, "tingling"), (3, None, None)],
    1: [(1, 4, None), (2, 8, "burning under the distal electrode")],
    2: [(1, 1, None), (2, 2, None), (3, 2, None)],
}
CHARTS = {
    0: {"channel": 1, "muscle": "triceps brachii", "side": "left", "electrode_size": "5x5 cm",
        "positions": "motor point; 3 cm proximal to the olecranon", "skin_before": "intact",
        "skin_after": "redness", "skin_after_note": "faded after 10 min",
        "notes": "=cmd|' /C calc'!A0 first session, good effort"},
    1: {"muscle": "triceps brachii", "side": "left", "skin_before": "intact",
        "notes": "ended early: discomfort"},
}  # fmt: skip


@dataclass
class ProgressFixture:
    store: Store
    actor: Actor
    url: str
    session_ids: list[int]


def build_progress(path: Path) -> ProgressFixture:
    url = f"sqlite:///{path}"
    clock = ManualUTC()
    store = open_store(url, clock=clock, hasher=FAST_HASHER)
    with store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist(THERAPIST, PASSWORD, "therapist")
        patient = repo.create_patient(CODE)
        repo.set_identity(patient.id, full_name=IDENTITY_NAME)
        repo.set_limits(patient.id, example_limits())
        patient_id = patient.id
    actor = store.authenticate(THERAPIST, PASSWORD)
    ids = []
    for n, day in enumerate(DAYS):
        clock.value = dt.datetime(2026, 3, day, 9, 0, tzinfo=dt.UTC)
        with store.unit_of_work(actor) as repo:
            sid = repo.start_session(patient_id, CONFIG).id
            repo.store_bank(sid, [Candidate(*c) for c in BANK])
            if n in CHARTS:
                repo.save_session_record(sid, **CHARTS[n])
        for index in range(4):
            selected = None if index == 0 else (0 if n == 0 else 3)
            T = 45 if selected is None else BANK[selected][3]
            sig = signals(index + n, T, stimulate=index > 0)
            began = clock.value + dt.timedelta(seconds=30 * (index + 1))
            record = TrialRecord(
                trial_index=index,
                status="complete",
                started_at=began,
                ended_at=began + dt.timedelta(seconds=len(sig["time_s"]) * TS),
                signals=sig,
                residual=np.array([1.0, 2.0, 0.5, 0.25]) * (index + 1),
                selected_candidate=selected,
                error_reference=0.5 / (index + 1),
            )
            with store.unit_of_work(actor) as repo:
                repo.add_trial(sid, record)
                for trial, rating, note in RATINGS[n]:
                    if trial == index and repo.rate_trial(sid, trial, rating, note).at_limit:
                        repo.record_comfort_decision(sid, trial, go_on=False)
        clock.advance(600)
        with store.unit_of_work(actor) as repo:
            repo.end_session(sid, "completed")
        ids.append(sid)
    return ProgressFixture(store, actor, url, ids)
