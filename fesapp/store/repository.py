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

from alembic.script import ScriptDirectory
from alembic.util.exc import CommandError
from argon2 import PasswordHasher
from sqlalchemy import Engine, select
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import sessionmaker

from fesapp.store.accounts import AccountsMixin, AuthError
from fesapp.store.base import Actor, Clock, utc_now
from fesapp.store.db import (
    StoreError,
    make_engine,
    make_readonly_engine,
    one_line,
    parse_url,
    resolve_url,
    sqlite_path,
    sqlite_writable,
)
from fesapp.store.identify import check_database
from fesapp.store.migrate import (
    alembic_config,
    current_revision,
    head_revision,
    upgrade_engine_checked,
)
from fesapp.store.models import AuditEntry, StoreMeta, Therapist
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

    # --- the database itself ----------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self.db.get(StoreMeta, key)
        return None if row is None else row.value

    def set_meta(self, key: str, value: str) -> None:
        self.require_admin("change what the database is")
        row = self.db.get(StoreMeta, key)
        old = None if row is None else row.value
        if row is None:
            self.db.add(StoreMeta(key=key, value=value))
        else:
            row.value = value
        if old != value:
            self.audit("store", None, key, old, value)

    def is_demo(self) -> bool:
        return self.meta("kind") == "demo"

    def has_admin(self) -> bool:
        """Whether any admin account exists (active or not)."""
        query = select(Therapist.id).where(Therapist.role == "admin").limit(1)
        return self.db.scalar(query) is not None


class Store:
    """An open database: an Engine plus the clock and password hasher the repository uses."""

    def __init__(
        self,
        engine: Engine,
        *,
        clock: Clock = utc_now,
        hasher: PasswordHasher | None = None,
        read_only: bool = False,
        url: str | None = None,
    ) -> None:
        self.engine = engine
        self._url = url  # shown instead of the engine's (a read-only engine's is "sqlite://")
        self.clock = clock
        self.hasher = hasher or PasswordHasher()  # argon2-cffi's default type is Argon2id
        # read-only: nothing is flushed, and a unit of work that changed anything is refused
        self.read_only = read_only
        self._sessions = sessionmaker(engine, expire_on_commit=False, autoflush=not read_only)
        self.interrupted: list[int] = []  # sessions marked interrupted when this store opened

    @property
    def url(self) -> str:
        return self._url or self.engine.url.render_as_string(hide_password=True)

    @contextmanager
    def unit_of_work(self, actor: Actor) -> Iterator[Repository]:
        session = self._sessions()
        repo = Repository(session, actor, self.clock, self.hasher)
        try:
            yield repo
            if self.read_only:
                dirty = any(session.is_modified(o) for o in session.dirty)
                changed = bool(session.new or session.deleted or dirty)
                session.rollback()
                if changed:
                    raise ReadOnlyStore(self._read_only_message())
            else:
                session.commit()
        except IntegrityError:
            session.rollback()
            raise
        except DBAPIError as exc:
            # e.g. a read-only file, a full disk, a lost server: the driver's message only;
            # str(exc) would print the statement's parameters (password hashes, signals).
            session.rollback()
            if self.read_only:  # e.g. an explicit flush: SQLite's "attempt to write a readonly"
                raise ReadOnlyStore(self._read_only_message()) from None
            raise StoreError(f"the database refused the change: {one_line(exc.orig)}") from None
        except BaseException:
            session.rollback()
            raise
        finally:
            repo._closed = True
            session.close()

    def _read_only_message(self) -> str:
        return (
            f"{self.url} is opened read-only (a read-only file or share): this change was "
            "not saved; use a writable copy"
        )

    def authenticate(self, username: str, password: str) -> Actor:
        """Check a login. The failure count and lockout are committed before an AuthError
        (UnknownUser, WrongPassword, AccountDisabled, AccountLocked) is raised."""
        if self.read_only:  # the password is checked; the failure count cannot be stored
            session = self._sessions()
            try:
                repo = Repository(session, Actor.system("login"), self.clock, self.hasher)
                outcome = repo.check_login(username, password)
            finally:
                session.rollback()
                session.close()
        else:
            with self.unit_of_work(Actor.system("login")) as repo:
                outcome = repo.check_login(username, password)
        if isinstance(outcome, AuthError):
            raise outcome
        return outcome

    def mark_interrupted(self) -> list[int]:
        """Mark sessions of dead processes interrupted (see `mark_interrupted_sessions`)."""
        with self.unit_of_work(Actor.system("recovery")) as repo:
            return repo.mark_interrupted_sessions()

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ReadOnlyStore(StoreError):
    """A change asked of a store opened read-only."""


def open_store(
    url: str | None = None,
    *,
    migrate: bool = True,
    create: bool = True,
    read_only: bool | None = False,
    clock: Clock = utc_now,
    hasher: PasswordHasher | None = None,
) -> Store:
    """Open the database at `url` (else $FESAPP_DB, else the per-user SQLite file) and
    migrate it to the head revision unless `migrate=False`.

    The database is identified first, by reading only (`fesapp.store.identify`): a foreign
    database is refused untouched, and with `create=False` so is one that does not exist yet
    (no file is created). At the head revision, sessions left running by a dead process are
    marked interrupted; their ids are in `Store.interrupted`.

    `read_only`: False (commands that write) refuses a SQLite file fesapp cannot write, with a
    message saying so; True opens read-only; None (commands that only read: exports, reports,
    checks) opens read-only exactly when the file cannot be written. A read-only store is
    never migrated nor marked: it must be at the head revision (else StoreError saying
    whether it is older or newer than this fesapp), and a unit of work that changes anything
    raises ReadOnlyStore."""
    check_database(url, create=create)
    path = sqlite_path(parse_url(resolve_url(url)))
    writable = path is None or sqlite_writable(path)
    if read_only or (read_only is None and not writable):
        return _open_read_only(url, clock, hasher)
    if not writable:
        raise StoreError(
            f"the database file {path} is read-only (file or folder not writable) and this "
            "command writes to it; exports, reports and `fesapp db check` can read it"
        )
    engine = make_engine(url)
    try:
        if migrate:
            upgrade_engine_checked(engine)
        store = Store(engine, clock=clock, hasher=hasher)
        if _at_head(engine):
            store.interrupted = store.mark_interrupted()
    except BaseException:
        engine.dispose()
        raise
    return store


def _open_read_only(url: str | None, clock: Clock, hasher: PasswordHasher | None) -> Store:
    engine = make_readonly_engine(url)
    try:
        parsed = parse_url(resolve_url(url))
        shown = parsed.render_as_string(hide_password=True)
        path = sqlite_path(parsed)
        where = str(path) if path is not None else shown
        try:
            with engine.connect() as connection:
                current = current_revision(connection)
        except DBAPIError as exc:
            raise StoreError(f"cannot read the database {where}: {one_line(exc.orig)}") from None
        head = head_revision()
        if current != head:
            scripts = ScriptDirectory.from_config(alembic_config())
            try:
                known = current is None or scripts.get_revision(current) is not None
            except CommandError:
                known = False
            if known:
                raise StoreError(
                    f"the read-only database {where} has schema revision {current}, older than "
                    f"this fesapp ({head}); it cannot be migrated read-only: upgrade a writable "
                    "copy with `fesapp db upgrade --db URL`, or read it with the fesapp that "
                    "wrote it"
                )
            raise StoreError(
                f"the read-only database {where} has schema revision {current}, unknown to "
                f"this fesapp (head {head}): it was written by a newer fesapp"
            )
        return Store(engine, clock=clock, hasher=hasher, read_only=True, url=shown)
    except BaseException:
        engine.dispose()
        raise


def _at_head(engine: Engine) -> bool:
    try:
        with engine.connect() as connection:
            return current_revision(connection) == head_revision()
    except DBAPIError as exc:
        where = engine.url.render_as_string(hide_password=True)
        raise StoreError(f"cannot read the database {where}: {one_line(exc.orig)}") from None
