"""Crash safety: a child writing trials is killed with SIGKILL at random moments.

Afterwards the SQLite file passes `PRAGMA integrity_check`, every trial the child reported as
committed is there and intact (signals decode with the right shapes), and no trial is marked
complete without all its signals.
"""

from __future__ import annotations

import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from fesapp.control.bank import grid_candidates
from fesapp.store import open_store, status
from fesapp.store.models import SIGNAL_NAMES
from tests.store.factories import FAST_HASHER, PASSWORD, SYSTEM, example_limits

ROOT = Path(__file__).resolve().parents[2]
KILLS = 20

CHILD = r"""
import sys, random
from fesapp.store import Actor, open_store
from tests.store.factories import FAST_HASHER, make_trial
url = sys.argv[1]
session_id, therapist_id, seed = map(int, sys.argv[2:5])
rng = random.Random(seed)
actor = Actor("tess", "therapist", therapist_id)
store = open_store(url, migrate=False, hasher=FAST_HASHER)
with store.unit_of_work(actor) as repo:
    index = len(repo.list_trials(session_id))
    bank = repo.bank_size(session_id)
print("ready", flush=True)
while True:
    n = rng.randrange(1, 3000)
    aborted = rng.random() < 0.2
    record = make_trial(index, n, status="aborted" if aborted else "complete", bank=bank,
                        selected_candidate=index % bank)
    with store.unit_of_work(actor) as repo:
        repo.add_trial(session_id, record)
    print("committed", index, n, flush=True)
    index += 1
"""


def _run_child(url: str, session_id: int, therapist_id: int, seed: int, rng: random.Random):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, url, str(session_id), str(therapist_id), str(seed)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert child.stdout is not None
    ready, _, _ = select.select([child.stdout], [], [], 20)
    assert ready and child.stdout.readline().strip() == "ready", child.stderr.read()
    time.sleep(rng.uniform(0.0, 0.3))
    child.send_signal(signal.SIGKILL)
    out, err = child.communicate(timeout=10)
    assert child.returncode == -signal.SIGKILL, err
    committed = {}
    for line in out.splitlines():
        if line.startswith("committed") and len(line.split()) == 3:  # a cut line was not reported
            _, index, n = line.split()
            committed[int(index)] = int(n)
    return committed


def test_sigkill_while_writing_trials_loses_at_most_the_trial_in_progress(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'crash.db'}"
    with open_store(url, hasher=FAST_HASHER) as store:
        with store.unit_of_work(SYSTEM) as repo:
            repo.create_therapist("tess", PASSWORD, "therapist")
            patient = repo.create_patient("P-CRASH")
            repo.set_limits(patient.id, example_limits())
        actor = store.authenticate("tess", PASSWORD)
        with store.unit_of_work(actor) as repo:
            session = repo.start_session(patient.id, {"task": "crash test"})
            grid = {"zeta": [0.7, 1.0], "omega": [5.0], "k": [0.3], "T": [200, 320]}
            repo.store_bank(session.id, grid_candidates(grid))

    rng = random.Random(20261213)
    reported: dict[int, int] = {}
    for kill in range(KILLS):
        reported.update(_run_child(url, session.id, actor.therapist_id, kill, rng))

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
