"""What every repository part shares: the bound Session, the acting user, the clock, audit."""

from __future__ import annotations

import datetime as dt
import json
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from argon2 import PasswordHasher
from sqlalchemy.orm import Session

from fesapp.store.errors import NotFound, PermissionDenied
from fesapp.store.models import AuditEntry, Base

Clock = Callable[[], dt.datetime]
M = TypeVar("M", bound=Base)


def utc_now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


@dataclass(frozen=True)
class Actor:
    """Who acts: a logged-in account, or the system (command line, start-up, login checks).

    `role` is 'therapist', 'admin' or 'system'; the system may do everything an admin may.
    """

    username: str
    role: str
    therapist_id: int | None = None

    @classmethod
    def system(cls, what: str = "cli") -> Actor:
        return cls(username=f"system:{what}", role="system")

    @property
    def is_admin(self) -> bool:
        return self.role in ("admin", "system")


def audit_value(value: Any) -> str | None:
    """Audit values are JSON text (datetimes as ISO 8601), None stays NULL."""
    if value is None:
        return None
    if isinstance(value, dt.datetime | dt.date):
        return json.dumps(value.isoformat())
    return json.dumps(value, sort_keys=True, default=str)


class RepositoryBase:
    """Holds one SQLAlchemy Session for one unit of work, on the thread that opened it."""

    def __init__(self, session: Session, actor: Actor, clock: Clock, hasher: PasswordHasher):
        self._session = session
        self._thread = threading.get_ident()
        self._closed = False
        self.actor = actor
        self.clock = clock
        self.hasher = hasher

    @property
    def db(self) -> Session:
        """The bound Session; refuses use from another thread or after the unit of work."""
        if self._closed:
            raise RuntimeError("this repository's unit of work is over; open a new one")
        if threading.get_ident() != self._thread:
            raise RuntimeError("a repository must stay on the thread that opened its unit of work")
        return self._session

    def now(self) -> dt.datetime:
        now = self.clock()
        if now.tzinfo is None:
            raise ValueError("the store clock must return timezone-aware datetimes")
        return now

    def require_admin(self, what: str) -> None:
        if not self.actor.is_admin:
            raise PermissionDenied(f"only an admin may {what} ({self.actor.username} is not)")

    def get_or_raise(self, model: type[M], key: Any, what: str) -> M:
        row = self.db.get(model, key)
        if row is None:
            raise NotFound(f"{what} {key} does not exist")
        return row

    def audit(self, entity: str, entity_id: int | None, field: str, old: Any, new: Any) -> None:
        self.db.add(
            AuditEntry(
                at=self.now(),
                actor=self.actor.username,
                actor_id=self.actor.therapist_id,
                entity=entity,
                entity_id=entity_id,
                field=field,
                old_value=audit_value(old),
                new_value=audit_value(new),
            )
        )

    def audit_changes(
        self,
        entity: str,
        entity_id: int | None,
        before: Mapping[str, Any],
        after: Mapping[str, Any],
    ) -> int:
        """One audit row per field whose value differs between `before` and `after`."""
        changed = 0
        for field in sorted(set(before) | set(after)):
            old, new = before.get(field), after.get(field)
            if old != new:
                self.audit(entity, entity_id, field, old, new)
                changed += 1
        return changed
