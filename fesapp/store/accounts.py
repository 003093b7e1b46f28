"""Therapist accounts: Argon2id hashes, password policy, login with lockout.

Login errors are distinct types so the app can log and react precisely, but `UnknownUser` and
`WrongPassword` share one `ui_message`, so a screen never reveals whether a user name exists.
An unknown user name still costs one hash verification, so timing does not reveal it either.
A disabled account is reported only after the right password; a locked account is reported as
locked (a therapist must learn to wait), which tells someone who tried 5 times that the name
exists: an accepted trade-off. Passwords are never logged, printed or written to the audit log.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import itertools
import unicodedata

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from sqlalchemy import select

from fesapp.store.base import Actor, RepositoryBase
from fesapp.store.errors import AlreadyExists, InvalidData, NotFound, StoreError
from fesapp.store.models import ROLES, Therapist

MIN_PASSWORD_LENGTH = 10
MAX_PASSWORD_LENGTH = 1024
MAX_FAILED_LOGINS = 5
LOCKOUT = dt.timedelta(minutes=5)
# What the audit log records instead of a password hash.
HASH_PLACEHOLDER = "(hash not recorded)"
_ACCOUNT_FIELDS = ("username", "role", "active", "failed_logins", "locked_until")


class PasswordPolicyError(InvalidData):
    """A new password that does not meet the policy; the message says why."""


class AuthError(StoreError):
    """A failed login. `ui_message` is what a login screen may show."""

    ui_message = "Login failed."

    def __init__(self, username: str, detail: str) -> None:
        super().__init__(detail)
        self.username = username


class UnknownUser(AuthError):
    ui_message = "Unknown user name or wrong password."


class WrongPassword(AuthError):
    ui_message = UnknownUser.ui_message


class AccountDisabled(AuthError):
    ui_message = "This account is disabled. Ask an administrator."


class AccountLocked(AuthError):
    def __init__(self, username: str, until: dt.datetime) -> None:
        super().__init__(username, f"account {username!r} is locked until {until.isoformat()}")
        self.until = until

    @property
    def ui_message(self) -> str:  # type: ignore[override]
        return f"Too many failed logins. Try again after {self.until:%H:%M} UTC."


def visible(text: str) -> str:
    """`text` without invisible characters: controls, format characters (zero-width space,
    joiners, BOM, direction marks), separators and other whitespace."""
    return "".join(c for c in text if unicodedata.category(c)[0] not in "CZ" and not c.isspace())


# A handful of the most common passwords of 10+ characters (the policy's minimum).
_COMMON = frozenset(
    {
        "1234567890",
        "0987654321",
        "qwertyuiop",
        "password12",
        "password123",
        "passwort12",
        "iloveyou12",
        "1q2w3e4r5t",
        "qwertzuiop",
        "azertyuiop",
        "abcdefghij",
        "letmein123",
    }
)


def _weak(password: str) -> str | None:
    """Why `password` is trivially weak, or None."""
    text = visible(password).casefold()
    if len(set(text)) < 4:
        return "it uses fewer than 4 different characters"
    steps = {ord(b) - ord(a) for a, b in itertools.pairwise(text)}
    if steps <= {1} or steps <= {-1}:
        return "it is a run of consecutive characters"
    for period in range(1, len(text) // 2 + 1):  # e.g. "abcabcabcabc"
        if len(text) % period == 0 and text == text[:period] * (len(text) // period):
            return "it repeats a short pattern"
    if text in _COMMON:
        return "it is one of the most common passwords"
    return None


def check_password_policy(password: str, username: str | None = None) -> None:
    if not isinstance(password, str):
        raise PasswordPolicyError("the password must be text")
    if password and not visible(password):
        raise PasswordPolicyError(
            "the password is blank: it has only spaces or invisible characters"
        )
    if len(visible(password)) < MIN_PASSWORD_LENGTH:
        raise PasswordPolicyError(
            f"the password is too short: use at least {MIN_PASSWORD_LENGTH} visible characters"
        )
    if len(password) > MAX_PASSWORD_LENGTH:
        raise PasswordPolicyError(f"the password is longer than {MAX_PASSWORD_LENGTH} characters")
    if not password.strip():
        raise PasswordPolicyError("the password must not be only spaces")
    if username is not None and visible(password).casefold() == username.casefold():
        raise PasswordPolicyError("the password must not be the user name")
    why = _weak(password)
    if why is not None:
        raise PasswordPolicyError(f"the password is too easy to guess: {why}")


def check_username(username: str) -> str:
    name = username.strip() if isinstance(username, str) else ""
    if not name or len(name) > 64 or any(c.isspace() for c in name) or not name.isprintable():
        raise InvalidData(
            f"user name {username!r} must be 1-64 printable characters without spaces"
        )
    return name


def _account_state(t: Therapist) -> dict[str, object]:
    return {f: getattr(t, f) for f in _ACCOUNT_FIELDS}


class AccountsMixin(RepositoryBase):
    """Account management (admin or system only, except changing one's own password)."""

    def get_therapist(self, username: str) -> Therapist:
        row = self.db.scalar(select(Therapist).where(Therapist.username == username))
        if row is None:
            raise NotFound(f"user {username!r} does not exist")
        return row

    def list_therapists(self) -> list[Therapist]:
        return list(self.db.scalars(select(Therapist).order_by(Therapist.username)))

    def create_therapist(self, username: str, password: str, role: str = "therapist") -> Therapist:
        self.require_admin("create accounts")
        name = check_username(username)
        if role not in ROLES:
            raise InvalidData(f"role must be one of {', '.join(ROLES)}, got {role!r}")
        check_password_policy(password, name)
        if self.db.scalar(select(Therapist.id).where(Therapist.username == name)) is not None:
            raise AlreadyExists(f"user {name!r} already exists")
        t = Therapist(
            username=name,
            password_hash=self.hasher.hash(password),
            role=role,
            active=True,
            failed_logins=0,
            locked_until=None,
            created_at=self.now(),
        )
        self.db.add(t)
        self.db.flush()
        self.audit_changes("therapist", t.id, {}, _account_state(t))
        self.audit("therapist", t.id, "password_hash", None, HASH_PLACEHOLDER)
        return t

    def set_password(self, username: str, password: str) -> Therapist:
        t = self.get_therapist(username)
        if not (self.actor.is_admin or self.actor.therapist_id == t.id):
            self.require_admin("change another user's password")
        check_password_policy(password, t.username)
        before = _account_state(t)
        t.password_hash = self.hasher.hash(password)
        t.failed_logins, t.locked_until = 0, None  # a new password also lifts a lockout
        self.audit("therapist", t.id, "password_hash", HASH_PLACEHOLDER, HASH_PLACEHOLDER)
        self.audit_changes("therapist", t.id, before, _account_state(t))
        return t

    def set_active(self, username: str, active: bool) -> Therapist:
        self.require_admin("enable or disable accounts")
        t = self.get_therapist(username)
        if not active and t.role == "admin" and t.active:
            self._keep_an_admin(t, "disable")
        before = _account_state(t)
        t.active = bool(active)
        self.audit_changes("therapist", t.id, before, _account_state(t))
        return t

    def disable_therapist(self, username: str) -> Therapist:
        return self.set_active(username, False)

    def set_role(self, username: str, role: str) -> Therapist:
        self.require_admin("change roles")
        if role not in ROLES:
            raise InvalidData(f"role must be one of {', '.join(ROLES)}, got {role!r}")
        t = self.get_therapist(username)
        if role != "admin" and t.role == "admin" and t.active:
            self._keep_an_admin(t, "demote")
        before = _account_state(t)
        t.role = role
        self.audit_changes("therapist", t.id, before, _account_state(t))
        return t

    def _keep_an_admin(self, t: Therapist, what: str) -> None:
        others = select(Therapist.id).where(
            Therapist.role == "admin", Therapist.active.is_(True), Therapist.id != t.id
        )
        if self.db.scalar(others.limit(1)) is None:
            raise InvalidData(
                f"cannot {what} {t.username!r}: it is the last active admin, and nobody could "
                "manage accounts any more"
            )

    def check_login(self, username: str, password: str) -> Actor | AuthError:
        """Verify a login and record its effect; returns (not raises) the error so that the
        caller can commit the failure count first. Use `Store.authenticate`."""
        t = self.db.scalar(select(Therapist).where(Therapist.username == username))
        if t is None:
            _burn_time(self.hasher, password)
            return UnknownUser(username, f"no user {username!r}")
        now = self.now()
        before = _account_state(t)
        if t.locked_until is not None:
            if now < t.locked_until:
                return AccountLocked(t.username, t.locked_until)
            t.locked_until, t.failed_logins = None, 0  # the lockout is over: a fresh count
        try:
            self.hasher.verify(t.password_hash, password)
        except VerifyMismatchError:
            t.failed_logins += 1
            if t.failed_logins >= MAX_FAILED_LOGINS:
                t.locked_until = now + LOCKOUT
            self.audit_changes("therapist", t.id, before, _account_state(t))
            if t.locked_until is not None:
                return AccountLocked(t.username, t.locked_until)
            return WrongPassword(t.username, f"wrong password for {t.username!r}")
        except (InvalidHashError, VerificationError) as exc:
            raise StoreError(f"the stored password hash of {t.username!r} is unusable") from exc
        if not t.active:
            self.audit_changes("therapist", t.id, before, _account_state(t))
            return AccountDisabled(t.username, f"account {t.username!r} is disabled")
        t.failed_logins = 0
        if self.hasher.check_needs_rehash(t.password_hash):
            t.password_hash = self.hasher.hash(password)
            self.audit("therapist", t.id, "password_hash", HASH_PLACEHOLDER, "(rehashed)")
        self.audit_changes("therapist", t.id, before, _account_state(t))
        return Actor(username=t.username, role=t.role, therapist_id=t.id)


_DUMMY_HASHES: dict[tuple[int, int, int], str] = {}


def _burn_time(hasher: PasswordHasher, password: str) -> None:
    """Verify against a throwaway hash with the same parameters, so unknown users take as long."""
    key = (hasher.time_cost, hasher.memory_cost, hasher.parallelism)
    if key not in _DUMMY_HASHES:
        _DUMMY_HASHES[key] = hasher.hash("not-a-password-of-anyone")
    with contextlib.suppress(VerificationError):
        hasher.verify(_DUMMY_HASHES[key], password)
