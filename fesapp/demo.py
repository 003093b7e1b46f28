"""The demo database of mock mode: created on first use, seeded with a demo admin and patient.

A demo account exists only in a database this module created (safety.md "People"); the UI says
DEMO on every screen while it is in use. The credentials are public on purpose: they open a
database of simulated patients that drives emulated devices only.

Which database is the demo one is recorded in it (`store_meta` kind = 'demo'), written only
when this module creates the database from nothing (no file, an empty file, no tables). A
database that already has fesapp's schema (`fesapp db upgrade`, a clinical database) is never
seeded: `open_demo_store` raises `NotADemoDatabase` instead. The one other case accepted is a
demo database from before the marker existed: the default demo location ($FESAPP_DEMO_DB or
`demo.db`) holding the demo account, which is then marked.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

from fesapp.store import Actor, ChannelLimit, NotFound, SafetyLimits, Store, StoreError, open_store
from fesapp.store.db import default_url, parse_url, resolve_url
from fesapp.store.identify import check_database
from fesapp.store.patients import limits_of

DEMO_USERNAME = "demo"
DEMO_PASSWORD = "demo-password"
DEMO_PATIENT = "DEMO-001"
DEMO_ENV = "FESAPP_DEMO_DB"

# Each demo channel's muscle and the joint-angle window of the joint it moves [deg], each
# channel naming its joint (`ChannelLimit.joint`: a session puts a joint on the channel naming
# it, fesapp.session.joints.joint_channels): channel 1 the elbow's triceps (the single-joint
# session's channel), elbow extension -10..145; channel 2 the shoulder's anterior deltoid,
# shoulder flexion -10..150; channel 3 the wrist extensors, wrist extension -30..70. They hold
# reach3's targets (57, 69 and 34 deg) with a wide margin, and channel 1's the elbow's 115 deg
# reach. So `--joints elbow,wrist` puts the elbow on 1 and the wrist on 3, and
# shoulder,elbow,wrist on 2, 1 and 3.
DEMO_CHANNELS = {1: "elbow", 2: "shoulder", 3: "wrist"}
DEMO_WINDOWS_DEG = {1: (-10.0, 145.0), 2: (-10.0, 150.0), 3: (-30.0, 70.0)}
# The demo's windows before channels named joints (migration 0011), written for joint j on
# channel j of shoulder,elbow,wrist: an older demo database still holding them gets the above.
_UNNAMED_WINDOWS_DEG = {1: (-10.0, 150.0), 2: (-10.0, 145.0), 3: (-30.0, 70.0)}

DEMO_LIMITS = SafetyLimits(
    channels=tuple(
        ChannelLimit(
            c,
            max_current_ma=40,
            max_pulse_width_us=400,
            angle_min_rad=math.radians(DEMO_WINDOWS_DEG[c][0]),
            angle_max_rad=math.radians(DEMO_WINDOWS_DEG[c][1]),
            joint=DEMO_CHANNELS[c],
        )
        for c in (1, 2, 3)
    ),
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


class NotADemoDatabase(StoreError):
    """The database exists and is not the demo database: no demo account goes into it."""


def is_demo_database(store: Store) -> bool:
    with store.unit_of_work(Actor.system("demo-check")) as repo:
        return repo.is_demo()


def open_demo_store(
    url: str | None = None, *, read_only: bool | None = False
) -> tuple[Store, Actor, int]:
    """Open (creating and seeding on first use) the demo database.

    Returns the store, the demo admin as actor, and the demo patient's id. Raises
    NotADemoDatabase (nothing written) for an existing database that is not the demo one.
    `read_only` as in `open_store` (a read-only demo database must be seeded already)."""
    url = demo_url() if url is None else url  # an empty --db is refused, not the default
    fresh = check_database(url, create=True) in ("missing", "empty")
    store = open_store(url, read_only=read_only)
    try:
        return (store, *_seed(store, url, fresh))
    except BaseException:
        store.close()
        raise


def _same(a: str, b: str) -> bool:
    return parse_url(resolve_url(a)) == parse_url(resolve_url(b))


def _seed(store: Store, url: str, fresh: bool) -> tuple[Actor, int]:
    system = Actor.system("demo-seed")
    with store.unit_of_work(system) as repo:
        if not fresh and not repo.is_demo():
            legacy = _same(url, demo_url()) and DEMO_USERNAME in {
                t.username for t in repo.list_therapists()
            }
            if not legacy:
                raise NotADemoDatabase(
                    f"{store.url} is not the demo database, so it gets no demo account: "
                    "log in with a real account, or leave out --db to use the demo database"
                )
        repo.set_meta("kind", "demo")
        try:
            demo = repo.get_therapist(DEMO_USERNAME)
        except NotFound:
            demo = repo.create_therapist(DEMO_USERNAME, DEMO_PASSWORD, role="admin")
        try:
            patient = repo.get_patient_by_code(DEMO_PATIENT)
        except NotFound:
            patient = repo.create_patient(DEMO_PATIENT)
        current = repo.current_limits(patient.id)
        if current is None:
            repo.set_limits(patient.id, DEMO_LIMITS)
        else:  # a demo database from before the multi-joint demo or the per-joint windows
            _add_demo_channels(repo, patient.id, limits_of(current))
        actor = Actor(demo.username, demo.role, demo.id)
        patient_id = patient.id
    return actor, patient_id


def _add_demo_channels(repo, patient_id: int, limits: SafetyLimits) -> None:
    """A new limits version with what the patient's limits lack of the demo's: its channels
    (channels 2 and 3 came with the multi-joint demo); in limits from before the per-joint
    windows (no channel has one), each demo channel's window and joint; in limits from before
    channels named joints (none names one), each demo channel's joint, and the demo's window
    where the channel still has the old demo's (written for joint j on channel j) or none. What
    the limits have keeps its values (a window a demo admin set stays, unnamed: the session
    then asks whose it is; a window or joint a demo admin cleared stays cleared while another
    channel keeps one); nothing is written when nothing is missing."""
    have = {c.channel for c in limits.channels}
    demo = {c.channel: c for c in DEMO_LIMITS.channels}
    channels = limits.channels
    if not any(c.has_window for c in channels):
        channels = tuple(_as_demo(c, demo[c.channel]) if c.channel in demo else c
                         for c in channels)  # fmt: skip
    elif not any(c.joint for c in channels):
        channels = tuple(_named_as_demo(c, demo[c.channel]) if c.channel in demo else c
                         for c in channels)  # fmt: skip
    channels += tuple(c for n, c in demo.items() if n not in have)
    if channels != limits.channels:
        repo.set_limits(patient_id, replace(limits, channels=channels))


def _as_demo(c: ChannelLimit, demo: ChannelLimit) -> ChannelLimit:
    """`c` with the demo channel's window and joint."""
    return replace(c, angle_min_rad=demo.angle_min_rad, angle_max_rad=demo.angle_max_rad,
                   joint=demo.joint)  # fmt: skip


def _named_as_demo(c: ChannelLimit, demo: ChannelLimit) -> ChannelLimit:
    """`c` from before channels named joints: the demo's window and joint when it has the old
    demo's window or none; else (a window a demo admin set) as it is."""
    if not c.has_window:
        return replace(c, joint=demo.joint)
    old = _UNNAMED_WINDOWS_DEG.get(c.channel)
    window = (math.degrees(c.angle_min_rad or 0.0), math.degrees(c.angle_max_rad or 0.0))
    same = old is not None and all(
        math.isclose(a, b, abs_tol=1e-9) for a, b in zip(window, old, strict=True)
    )
    if same:
        return _as_demo(c, demo)
    return c
