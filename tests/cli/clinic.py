"""A small clinical database for CLI tests: an admin, a therapist, patient P-017 with the demo
limits. `login(monkeypatch, name)` sets the script login of FESAPP_USER/FESAPP_PASSWORD."""

from __future__ import annotations

from pathlib import Path

import pytest
from argon2 import PasswordHasher

from fesapp.demo import DEMO_LIMITS
from fesapp.store import Actor, open_store

ADMIN, THERAPIST, PASSWORD = "admin1", "thera1", "correct-horse-battery"
CODE = "P-017"
FAST_HASHER = PasswordHasher(time_cost=1, memory_cost=8, parallelism=1)


def make_clinic(path: Path) -> str:
    url = f"sqlite:///{path}"
    with open_store(url, hasher=FAST_HASHER) as store:
        with store.unit_of_work(Actor.system("test")) as repo:
            repo.create_therapist(ADMIN, PASSWORD, "admin")
        admin = store.authenticate(ADMIN, PASSWORD)
        with store.unit_of_work(admin) as repo:
            repo.create_therapist(THERAPIST, PASSWORD, "therapist")
            patient = repo.create_patient(CODE)
            repo.set_limits(patient.id, DEMO_LIMITS)
    return url


def login(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    monkeypatch.setenv("FESAPP_USER", name)
    monkeypatch.setenv("FESAPP_PASSWORD", PASSWORD)
