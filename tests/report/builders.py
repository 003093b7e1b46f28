"""A fixed therapy session in a fresh SQLite store, built through the repository API only.

Values come from arithmetic only (no sin/exp), so the stored numbers, and the golden exports
made from them, are the same on every IEEE-754 machine.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fesapp.store import Actor, EventRecord, Store, TrialRecord, open_store
from tests.store.factories import FAST_HASHER, PASSWORD, SYSTEM, ManualUTC, example_limits

CODE = "P-042"
IDENTITY_NAME = "Erika Mustermann-Identitaet"
THERAPIST = "tess"
N = 60
TS = 0.01
ABORT_REASON = "angle-window: angle 2.31 rad above the limit 2.2 rad"
CONFIG = {
    "task": {"kernel_rad": [1.5], "N": N, "Ts": TS},
    "grid": {"zeta": [0.7, 1.0], "omega": [5.0, 8.0], "k": [0.3, 0.5], "T": [40, 50]},
    "Q": 10.0,
    "dwell": 1,
    "modes": {"residual": "cumulative", "on_switch": "reset"},
    "hardware": {"stimulator": "mock:rehastim2", "encoder": "mock:can", "channels": [1, 2]},
    "stimulation": {"frequency_hz": 40.0},  # the dose's delivered charge needs it
}
# the therapist's record: (trial, rating or None = skipped, note); 8 reaches the limit of 7
RATINGS = [(1, 2, None), (2, None, "patient talking"), (3, 8, "=tingling"), (5, 4, None)]
CHART = {
    "channel": 1, "muscle": "triceps", "side": "left", "electrode_size": "5x5 cm",
    "positions": "motor point, 3 cm above the olecranon", "skin_before": "intact",
    "skin_after": "redness", "skin_after_note": "faded within 10 min",
    "notes": "good effort; tired after trial 5",
}  # fmt: skip
# (zeta, omega, k, T): a small bank; trials select 0, then switch to 3.
BANK = [(0.7, 5.0, 0.3, 40), (1.0, 5.0, 0.5, 50), (0.7, 8.0, 0.3, 40), (1.0, 8.0, 0.5, 50)]


@dataclass(frozen=True)
class Candidate:
    zeta: float
    omega: float
    k: float
    T: int


@dataclass
class FixedSession:
    store: Store
    actor: Actor
    session_id: int
    url: str


def minimum_jerk(n: int, T: int, amplitude: float) -> np.ndarray:
    s = np.clip(np.arange(n) / T, 0.0, 1.0)
    return amplitude * (10 * s**3 - 15 * s**4 + 6 * s**5)


def signals(trial: int, T: int, stimulate: bool, n: int = N) -> dict[str, np.ndarray]:
    ref = minimum_jerk(n, T, 1.5)
    voluntary = ref * 0.5
    gain = 0.5 + 0.1 * min(trial, 4)
    angle = (voluntary + (gain - 0.5) * ref).astype(np.float32)
    u = np.maximum(ref - angle, 0.0) if stimulate else np.zeros(n)
    pw = np.round(np.minimum(100 * u, 250)).astype(np.int16)
    cur = np.where(pw > 0, 20, 0).astype(np.uint8)
    return {
        "time_s": np.arange(n) * TS,
        "reference": ref.reshape(n, 1),
        "angle": angle.reshape(n, 1),
        "applied_input": np.column_stack([u, u / 2]),
        "pulse_width_us": np.column_stack([pw, pw // 2]),
        "current_ma": np.column_stack([cur, cur]),
        "voluntary_effort": voluntary.reshape(n, 1),
    }


# The patient's own effort k after each trial (clinical mode), binary fractions so the exports
# are exact: trial 0's k is still uncertain, trials 4 (aborted) and 5 are check trials.
EFFORT: dict[int, dict[str, object]] = {
    0: {"k_shown": 1.125, "k_se": 0.5, "k_uncertain": True},
    1: {"k_shown": 0.5, "k_se": 0.125, "k_uncertain": False, "k_measured_trial": 0,
        "stim_effect": 1.0625},
    2: {"k_shown": 0.375, "k_se": 0.0625, "k_uncertain": False, "k_measured_trial": 1,
        "stim_effect": 1.03125},
    3: {"k_shown": 0.25, "k_se": 0.03125, "k_uncertain": False, "k_measured_trial": 2,
        "stim_effect": 0.96875},
    4: {"check_trial": True, "assistance": 0.75},
    5: {"k_shown": 0.3125, "k_se": 0.015625, "k_uncertain": False, "k_measured_trial": 5,
        "check_trial": True, "assistance": 0.75},
}  # fmt: skip
NORMAL = {"check_trial": False, "assistance": 1.0}  # a stimulated trial with the full input


def build(path: Path) -> FixedSession:
    url = f"sqlite:///{path}"
    clock = ManualUTC()
    store = open_store(url, clock=clock, hasher=FAST_HASHER)
    with store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist(THERAPIST, PASSWORD, "therapist")
        patient = repo.create_patient(CODE)
        repo.set_identity(patient.id, full_name=IDENTITY_NAME, date_of_birth=dt.date(1950, 1, 2))
        repo.set_limits(patient.id, example_limits())
        patient_id = patient.id
    actor = store.authenticate(THERAPIST, PASSWORD)
    clock.advance(60)
    with store.unit_of_work(actor) as repo:
        session_id = repo.start_session(patient_id, CONFIG).id
        repo.store_bank(session_id, [Candidate(*c) for c in BANK])
    start = clock.value
    plan = [  # (trial, selected, switched, status)
        (0, None, False, "complete"),
        (1, 0, False, "complete"),
        (2, 3, True, "complete"),
        (3, 3, False, "complete"),
        (4, 3, False, "aborted"),
        (5, 3, False, "complete"),
    ]
    for index, selected, switched, status in plan:
        T = 45 if selected is None else BANK[selected][3]
        sig = signals(index, T, stimulate=index > 0)
        events: list[EventRecord] = []
        if status == "aborted":
            keep = 25  # samples up to the fault; not every signal recorded
            sig = {k: sig[k][:keep] for k in ("time_s", "angle", "pulse_width_us", "current_ma")}
            events.append(EventRecord("violation", {"reason": ABORT_REASON}, trial_time_s=0.24))
        if index == 3:
            events.append(
                EventRecord(
                    "clipped", {"channel": 1, "limit": "ramp", "samples": 2}, trial_time_s=0.1
                )
            )
        n = len(sig["time_s"])
        began = start + dt.timedelta(seconds=30 * index)
        record = TrialRecord(
            trial_index=index,
            status=status,
            started_at=began,
            ended_at=began + dt.timedelta(seconds=n * TS),
            signals=sig,
            residual=np.array([1.0, 2.0, 0.5, 0.25]) * (index + 1),
            selected_candidate=selected,
            switched=switched,
            error_reference=None if status == "aborted" else 0.5 / (index + 1),
            error_intent=None if status == "aborted" else 0.625 / (index + 1),
            abort_reason=ABORT_REASON if status == "aborted" else None,
            events=events,
            **((NORMAL if index > 0 else {}) | EFFORT[index]),  # type: ignore[arg-type]
        )
        with store.unit_of_work(actor) as repo:
            repo.add_trial(session_id, record)
    clock.value = start + dt.timedelta(seconds=200)
    with store.unit_of_work(actor) as repo:
        for index, rating, note in RATINGS:
            if repo.rate_trial(session_id, index, rating, note).at_limit:
                repo.record_comfort_decision(session_id, index, go_on=True)
        repo.save_session_record(session_id, **CHART)
    with store.unit_of_work(actor) as repo:
        repo.add_event(session_id, EventRecord("note", {"text": "patient tired after trial 5"}))
        repo.end_session(session_id, "completed")
    return FixedSession(store, actor, session_id, url)
