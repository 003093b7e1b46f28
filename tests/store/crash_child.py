"""The writer process of the crash test: adds trials forever until it is killed.

It appends `committed INDEX N` to a log file after each commit (one os.write each, so a line is
either whole or cut short), which tells the parent which trials must have survived.
"""

from __future__ import annotations

import os
import random
from typing import Any

from fesapp.store import Actor, Store
from fesapp.store.db import make_engine
from tests.store.factories import FAST_HASHER, make_trial


def write_trials(url: str, session_id: int, therapist_id: int, seed: int, log: str, ready: Any):
    rng = random.Random(seed)
    actor = Actor("tess", "therapist", therapist_id)
    store = Store(make_engine(url), hasher=FAST_HASHER)
    with store.unit_of_work(actor) as repo:
        index = len(repo.list_trials(session_id))
        bank = repo.bank_size(session_id)
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    ready.set()
    while True:
        n = rng.randrange(1, 3000)
        status = "aborted" if rng.random() < 0.2 else "complete"
        record = make_trial(index, n, status=status, bank=bank, selected_candidate=index % bank)
        with store.unit_of_work(actor) as repo:
            repo.add_trial(session_id, record)
        os.write(fd, f"committed {index} {n}\n".encode())
        index += 1
