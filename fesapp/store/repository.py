"""The repository and its units of work.

One user action = one unit of work = one SQLAlchemy Session and one transaction:

    store = open_store()                       # migrates to head first
    actor = store.authenticate("alice", pw)    # raises an AuthError subclass on failure
    with store.unit_of_work(actor) as repo:    # commit on success, rollback on any error
        patient = repo.create_patient("P-017")

A repository refuses use from another thread and after its `with` block. Objects it returns
stay readable after the block (expire_on_commit=False) but relationships not loaded inside it
cannot be loaded later; `load_session` loads everything a report needs.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from argon2 import PasswordHasher
from sqlalchemy import Engine, select
from sqlalchemy.orm import sessionmaker

from fesapp.store.accounts import AccountsMixin, AuthError
from fesapp.store.base import Actor, Clock, utc_now
from fesapp.store.db import make_engine
from fesapp.store.migrate import upgrade_engine_checked
from fesapp.store.models import AuditEntry
from fesapp.store.patients import PatientsMixin
from fesapp.store.records import RecordsMixin
from fesapp.store.sessions import SessionsMixin


class Repository(PatientsMixin, AccountsMixin, SessionsMixin, RecordsMixin):
    """All data operations, bound to one Session of one unit of work (see the mixins)."""

    def audit_entries(
        self, entity: str | None = None, entity_id: int | None = None
    ) -> list[AuditEntry]:
        """Audit rows, oldest first, optionally of one entity (and id)."""
        query = select(AuditEntry).order_by(AuditEntry.id)
        if entity is not None:
            query = query.where(AuditEntry.entity == entity)
        if entity_id is not None:
            query = query.where(AuditEntry.entity_id == entity_id)
        return list(self.db.scalars(query))


class Store:
    """An open database: an Engine plus the clock and password hasher the repository uses."""

    def __init__(
        self, engine: Engine, *, clock: Clock = utc_now, hasher: PasswordHasher | None = None
    ) -> None:
        self.engine = engine
        self.clock = clock
        self.hasher = hasher or PasswordHasher()  # argon2-cffi's default type is Argon2id
        self._sessions = sessionmaker(engine, expire_on_commit=False)

    @property
    def url(self) -> str:
        return self.engine.url.render_as_string(hide_password=True)

    @contextmanager
    def unit_of_work(self, actor: Actor) -> Iterator[Repository]:
        session = self._sessions()
        repo = Repository(session, actor, self.clock, self.hasher)
        try:
            yield repo
            session.commit()
        except BaseException:
            session.rollback()
            raise
        finally:
            repo._closed = True
            session.close()

    def authenticate(self, username: str, password: str) -> Actor:
        """Check a login. The failure count and lockout are committed before an AuthError
        (UnknownUser, WrongPassword, AccountDisabled, AccountLocked) is raised."""
        with self.unit_of_work(Actor.system("login")) as repo:
            outcome = repo.check_login(username, password)
        if isinstance(outcome, AuthError):
            raise outcome
        return outcome

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_store(
    url: str | None = None,
    *,
    migrate: bool = True,
    clock: Clock = utc_now,
    hasher: PasswordHasher | None = None,
) -> Store:
    """Open the database at `url` (else $FESAPP_DB, else the per-user SQLite file), creating
    it if needed, and migrate it to the head revision unless `migrate=False`."""
    engine = make_engine(url)
    try:
        if migrate:
            upgrade_engine_checked(engine)
    except BaseException:
        engine.dispose()
        raise
    return Store(engine, clock=clock, hasher=hasher)
