"""Crash safety: a child writing trials is killed with SIGKILL at random moments.

Afterwards the SQLite file passes `PRAGMA integrity_check`, every trial the child reported as
committed is there and intact (signals decode with the right shapes), and no trial is marked
complete without all its signals.
"""

from __future__ import annotations

import multiprocessing
import os
import random
import signal
import time
from pathlib import Path

from fesapp.control.bank import grid_candidates
from fesapp.store import open_store, status
from fesapp.store.models import SIGNAL_NAMES
from tests.store.crash_child import write_trials
from tests.store.factories import FAST_HASHER, PASSWORD, SYSTEM, example_limits

KILLS = 25
# A fork server with the store preloaded starts writers in milliseconds; it has never opened
# the database, so every writer starts from a clean process image.
_CONTEXT = multiprocessing.get_context("forkserver")
_CONTEXT.set_forkserver_preload(["fesapp.store", "tests.store.crash_child"])


def _run_child(url: str, session_id: int, therapist_id: int, seed: int, rng, log: Path):
    ready = _CONTEXT.Event()
    child = _CONTEXT.Process(
        target=write_trials, args=(url, session_id, therapist_id, seed, str(log), ready)
    )
    child.start()
    assert ready.wait(30), "the writer did not start"
    time.sleep(rng.uniform(0.0, 0.3))
    os.kill(child.pid, signal.SIGKILL)
    child.join(10)
    assert child.exitcode == -signal.SIGKILL


def _reported(log: Path) -> dict[int, int]:
    committed = {}
    for line in log.read_text().splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "committed":  # a line cut by the kill is not counted
            committed[int(parts[1])] = int(parts[2])
    return committed


def test_sigkill_while_writing_trials_loses_at_most_the_trial_in_progress(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'crash.db'}"
    with open_store(url, hasher=FAST_HASHER) as store:
        with store.unit_of_work(SYSTEM) as repo:
            repo.create_therapist("tess", PASSWORD, "therapist")
            patient = repo.create_patient("P-CRASH-1")
            repo.set_limits(patient.id, example_limits())
        actor = store.authenticate("tess", PASSWORD)
        with store.unit_of_work(actor) as repo:
            session = repo.start_session(patient.id, {"task": "crash test"})
            grid = {"zeta": [0.7, 1.0], "omega": [5.0], "k": [0.3], "T": [200, 320]}
            repo.store_bank(session.id, grid_candidates(grid))

    rng = random.Random(20261213)
    log = tmp_path / "committed.log"
    for kill in range(KILLS):
        _run_child(url, session.id, actor.therapist_id, kill, rng, log)
    reported = _reported(log)

    st = status(url)
    assert st.integrity == "ok" and st.current == st.head
    with (
        open_store(url, migrate=False, hasher=FAST_HASHER) as store,
        store.unit_of_work(SYSTEM) as repo,
    ):
        trials = repo.load_session(session.id).trials
    assert len(reported) >= KILLS // 2, "too few commits to exercise anything"
    print(f"{KILLS} kills, {len(reported)} commits reported, {len(trials)} trials stored")
    indices = [t.trial_index for t in trials]
    assert indices == list(range(len(trials)))  # nothing half-written in between
    by_index = {t.trial_index: t for t in trials}
    for index, n in reported.items():  # durability: every reported commit survived
        assert by_index[index].n_samples == n
    for trial in trials:
        names = {s.name for s in trial.signals}
        if trial.status == "complete":
            assert names == set(SIGNAL_NAMES), trial.trial_index
        else:
            assert "time_s" in names and trial.abort_reason
        for sig in trial.signals:
            assert sig.array().shape[0] == trial.n_samples
        assert trial.residual is not None and trial.residual.array().shape == (4,)
