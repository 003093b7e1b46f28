"""Fixtures of the TUI tests: a seeded store on a temp file with a fixed clock, and the app."""

from __future__ import annotations

import asyncio
import datetime as dt
import functools
import time

import pytest
from argon2 import PasswordHasher

from fesapp.demo import DEMO_LIMITS, DEMO_PASSWORD, DEMO_PATIENT, DEMO_USERNAME
from fesapp.store import Actor, open_store

FIXED = dt.datetime(2026, 3, 2, 9, 30, tzinfo=dt.UTC)
THERAPIST, THERAPIST_PASSWORD = "tina", "therapist-pass-1"


class Seeded:
    def __init__(self, store, admin: Actor, patient_id: int, path) -> None:
        self.store, self.admin, self.patient_id, self.path = store, admin, patient_id, path


@pytest.fixture(autouse=True)
def no_saved_rigs(tmp_path, monkeypatch):
    """The screens as on a computer without saved rigs (a developer's own rigs.toml would
    change the new-session form); tests that want rigs save them here."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.setenv("XDG_CONFIG_DIRS", str(tmp_path / "etc"))


@pytest.fixture
def seeded(tmp_path):
    """The demo content (admin `demo`, patient DEMO-001 with limits) plus a therapist, with
    every timestamp at FIXED so that screens are the same on every run."""
    # A cheap Argon2id: these tests are about screens, not hash strength.
    hasher = PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
    store = open_store(f"sqlite:///{tmp_path / 'tui.db'}", clock=lambda: FIXED, hasher=hasher)
    with store.unit_of_work(Actor.system("test")) as repo:
        admin = repo.create_therapist(DEMO_USERNAME, DEMO_PASSWORD, role="admin")
        repo.create_therapist(THERAPIST, THERAPIST_PASSWORD, role="therapist")
        patient = repo.create_patient(DEMO_PATIENT)
        repo.set_limits(patient.id, DEMO_LIMITS)
        actor = Actor(admin.username, admin.role, admin.id)
        pid = patient.id
    yield Seeded(store, actor, pid, tmp_path)
    store.close()


@pytest.fixture
def make_app(seeded, monkeypatch):
    from fesapp.tui.app import FesApp
    from fesapp.tui.screens.live import LiveSessionScreen

    # Tests press T as soon as the state is READY; the key-repeat guard has its own test.
    monkeypatch.setattr(LiveSessionScreen, "REPEAT_GUARD_S", 0.0)
    # The session-chart forms have their own tests (test_clinical_record.py).
    monkeypatch.setattr(LiveSessionScreen, "ASK_CHART", False)

    def make(**kwargs):
        options = {
            "mock": True,
            "demo_credentials": (DEMO_USERNAME, DEMO_PASSWORD),
            "realtime": False,
            "export_dir": str(seeded.path / "exports"),
        }
        return FesApp(seeded.store, **(options | kwargs))

    return make


async def until(pilot, condition, timeout: float = 10.0, what: str = "condition") -> None:
    """Let the app run until `condition()` holds (trials run on their own threads)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)  # the app runs meanwhile (a pilot pause costs more)
    await pilot.pause()


async def login(
    pilot, username: str = DEMO_USERNAME, password: str = DEMO_PASSWORD, *, typed: bool = False
) -> None:
    """Log in through the login screen: typed key by key, or (faster) filled in and submitted."""
    app = pilot.app
    if typed:
        await pilot.click("#username")
        await pilot.press(*username, "enter", *password, "enter")
    else:
        app.screen.query_one("#username").value = username
        app.screen.query_one("#password").value = password
        await pilot.click("#login")
    await app.workers.wait_for_complete()
    await pilot.pause()


def sync(fn):
    """Run an async test body with asyncio.run (no async pytest plugin is installed)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        return asyncio.run(fn(*args, **kwargs))

    return wrapper
