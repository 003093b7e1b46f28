"""Accounts: Argon2id, password policy, lockout with an injected clock, rehash, disabled."""

from __future__ import annotations

import pytest
from argon2 import PasswordHasher
from argon2.low_level import Type

from fesapp.store import (
    AccountDisabled,
    AccountLocked,
    AlreadyExists,
    InvalidData,
    PasswordPolicyError,
    PermissionDenied,
    UnknownUser,
    WrongPassword,
    open_store,
)
from fesapp.store.accounts import LOCKOUT, MAX_FAILED_LOGINS, check_password_policy
from tests.store.factories import FAST_HASHER, PASSWORD, SYSTEM


@pytest.fixture
def ann(store) -> int:
    with store.unit_of_work(SYSTEM) as repo:
        return repo.create_therapist("ann", PASSWORD, "therapist").id


def test_hash_is_argon2id_and_login_works(store, ann) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        stored = repo.get_therapist("ann").password_hash
    assert stored.startswith("$argon2id$") and PASSWORD not in stored
    actor = store.authenticate("ann", PASSWORD)
    assert (actor.username, actor.role, actor.therapist_id) == ("ann", "therapist", ann)


def test_unknown_user_and_wrong_password_look_the_same_to_the_user(store, ann) -> None:
    with pytest.raises(UnknownUser) as unknown:
        store.authenticate("bob", PASSWORD)
    with pytest.raises(WrongPassword) as wrong:
        store.authenticate("ann", "not the password")
    assert unknown.value.ui_message == wrong.value.ui_message
    assert "bob" not in unknown.value.ui_message
    assert PASSWORD not in str(unknown.value) and "not the password" not in str(wrong.value)


def test_lockout_after_five_failures_for_five_minutes(store, clock, ann) -> None:
    for _ in range(MAX_FAILED_LOGINS - 1):
        with pytest.raises(WrongPassword):
            store.authenticate("ann", "wrong password")
    with pytest.raises(AccountLocked) as locked:
        store.authenticate("ann", "wrong password")
    assert locked.value.until == clock() + LOCKOUT
    # Even the right password is refused while locked, and the lock does not move.
    clock.advance(LOCKOUT.total_seconds() - 1)
    with pytest.raises(AccountLocked) as still:
        store.authenticate("ann", PASSWORD)
    assert still.value.until == locked.value.until
    assert "Try again after" in still.value.ui_message
    clock.advance(1)
    assert store.authenticate("ann", PASSWORD).username == "ann"
    with store.unit_of_work(SYSTEM) as repo:
        t = repo.get_therapist("ann")
        assert (t.failed_logins, t.locked_until) == (0, None)
        fields = [a.field for a in repo.audit_entries("therapist", ann)]
    assert fields.count("locked_until") == 2  # set, then lifted: recorded


def test_after_a_lockout_the_count_starts_again(store, clock, ann) -> None:
    for _ in range(MAX_FAILED_LOGINS):
        with pytest.raises((WrongPassword, AccountLocked)):
            store.authenticate("ann", "wrong password")
    clock.advance(LOCKOUT.total_seconds())
    with pytest.raises(WrongPassword):
        store.authenticate("ann", "wrong password")
    with store.unit_of_work(SYSTEM) as repo:
        assert repo.get_therapist("ann").failed_logins == 1


def test_new_password_lifts_the_lockout(store, ann) -> None:
    for _ in range(MAX_FAILED_LOGINS):
        with pytest.raises((WrongPassword, AccountLocked)):
            store.authenticate("ann", "wrong password")
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_password("ann", "a brand new password")
    assert store.authenticate("ann", "a brand new password").username == "ann"
    with pytest.raises(WrongPassword):
        store.authenticate("ann", PASSWORD)


def test_disabled_account_is_told_only_after_the_right_password(store, ann) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        repo.disable_therapist("ann")
    with pytest.raises(WrongPassword):
        store.authenticate("ann", "wrong password")
    with pytest.raises(AccountDisabled, match="disabled"):
        store.authenticate("ann", PASSWORD)
    with store.unit_of_work(SYSTEM) as repo:
        repo.set_active("ann", True)
    store.authenticate("ann", PASSWORD)


def test_rehash_on_login_when_parameters_changed(db_url, clock) -> None:
    old = PasswordHasher(time_cost=1, memory_cost=32, parallelism=1, type=Type.ID)
    with open_store(db_url, clock=clock, hasher=old) as store, store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist("ann", PASSWORD, "admin")
        before = repo.get_therapist("ann").password_hash
    with open_store(db_url, clock=clock, hasher=FAST_HASHER) as store:
        assert FAST_HASHER.check_needs_rehash(before)
        store.authenticate("ann", PASSWORD)
        with store.unit_of_work(SYSTEM) as repo:
            after = repo.get_therapist("ann").password_hash
            assert [a.new_value for a in repo.audit_entries("therapist")][-1] == '"(rehashed)"'
        assert after != before and not FAST_HASHER.check_needs_rehash(after)
        store.authenticate("ann", PASSWORD)  # the new hash verifies
        with store.unit_of_work(SYSTEM) as repo:
            assert repo.get_therapist("ann").password_hash == after  # no second rehash


@pytest.mark.parametrize(
    ("password", "message"),
    [
        ("short", "at least 10 visible characters"),
        (" " * 12, "blank"),
        ("ann" * 4, None),
        # issue 12 item 7: blank after stripping invisible characters, trivially weak
        ("\u200b" * 12, "blank"),
        ("\u200b\u00a0\ufeff\u2060\t" * 3, "blank"),
        ("short\u200b\u200b\u200b\u200b\u200b\u200b", "at least 10 visible"),
        ("a" * 12, "fewer than 4 different"),
        ("abababababab", "fewer than 4 different"),
        ("abcdefghijkl", "consecutive"),
        ("9876543210", "consecutive"),
        ("abcdeabcdeabcde", "repeats a short pattern"),
        ("qwertyuiop", "most common"),
    ],
)
def test_password_policy(store, password: str, message: str | None) -> None:
    with (
        pytest.raises(PasswordPolicyError, match=message or "user name"),
        store.unit_of_work(SYSTEM) as repo,
    ):
        repo.create_therapist("annannannann", password)


@pytest.mark.parametrize("password", ["correct horse battery", "x7#Lp9!qR2", "zq8 vw3 mk1 pt"])
def test_reasonable_passwords_pass_the_policy(password: str) -> None:
    check_password_policy(password, "ann")


def test_the_last_active_admin_cannot_be_disabled_or_demoted(store) -> None:
    with store.unit_of_work(SYSTEM) as repo:
        repo.create_therapist("adam", PASSWORD, "admin")
        with pytest.raises(InvalidData, match="last active admin"):
            repo.set_active("adam", False)
        with pytest.raises(InvalidData, match="last active admin"):
            repo.set_role("adam", "therapist")
        repo.create_therapist("bob", PASSWORD, "admin")
        repo.set_active("adam", False)  # another admin remains


def test_account_management_rules(store, ann) -> None:
    therapist = store.authenticate("ann", PASSWORD)
    with store.unit_of_work(therapist) as repo:
        with pytest.raises(PermissionDenied):
            repo.create_therapist("bob", PASSWORD)
        with pytest.raises(PermissionDenied):
            repo.disable_therapist("ann")
        repo.set_password("ann", "my own new password")  # one's own password is allowed
    with store.unit_of_work(SYSTEM) as repo:
        with pytest.raises(AlreadyExists):
            repo.create_therapist("ann", PASSWORD)
        with pytest.raises(InvalidData, match="role"):
            repo.create_therapist("bob", PASSWORD, "root")
        with pytest.raises(InvalidData, match="user name"):
            repo.create_therapist("bad name", PASSWORD)
        repo.create_therapist("bob", PASSWORD, "admin")
        assert [(t.username, t.role) for t in repo.list_therapists()] == [
            ("ann", "therapist"),
            ("bob", "admin"),
        ]
    admin = store.authenticate("bob", PASSWORD)
    with store.unit_of_work(admin) as repo:
        repo.disable_therapist("ann")
        assert [a.actor for a in repo.audit_entries("therapist")][-1] == "bob"
