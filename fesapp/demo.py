"""The demo database of mock mode: created on first use, seeded with a demo admin and patient.

A demo account exists only in a database this module created (safety.md "People"); the UI says
DEMO on every screen while it is in use. The credentials are public on purpose: they open a
database of simulated patients that drives emulated devices only.
"""

from __future__ import annotations

import os

from fesapp.store import Actor, ChannelLimit, NotFound, SafetyLimits, Store, open_store
from fesapp.store.db import default_url

DEMO_USERNAME = "demo"
DEMO_PASSWORD = "demo-password"
DEMO_PATIENT = "DEMO-001"
DEMO_ENV = "FESAPP_DEMO_DB"

DEMO_LIMITS = SafetyLimits(
    channels=(ChannelLimit(1, max_current_ma=40, max_pulse_width_us=400),),
    max_frequency_hz=40.0,
    max_pulse_width_step_us=80.0,
    angle_min_rad=-0.35,
    angle_max_rad=2.6,
    max_trial_s=10.0,
    max_session_s=3600.0,
)


def demo_url() -> str:
    """$FESAPP_DEMO_DB, else `demo.db` beside the default database (never the clinical one)."""
    if os.environ.get(DEMO_ENV):
        return os.environ[DEMO_ENV]
    return default_url().rsplit("/", 1)[0] + "/demo.db"


def open_demo_store(url: str | None = None) -> tuple[Store, Actor, int]:
    """Open (creating and seeding on first use) the demo database.

    Returns the store, the demo admin as actor, and the demo patient's id."""
    store = open_store(url or demo_url())
    system = Actor.system("demo-seed")
    with store.unit_of_work(system) as repo:
        if not repo.list_therapists():
            repo.create_therapist(DEMO_USERNAME, DEMO_PASSWORD, role="admin")
        try:
            patient = repo.get_patient_by_code(DEMO_PATIENT)
        except NotFound:
            patient = repo.create_patient(DEMO_PATIENT)
        if repo.current_limits(patient.id) is None:
            repo.set_limits(patient.id, DEMO_LIMITS)
        demo = repo.get_therapist(DEMO_USERNAME)
        actor = Actor(demo.username, demo.role, demo.id)
        patient_id = patient.id
    return store, actor, patient_id
