"""Logging in from the command line: `FESAPP_USER` and `FESAPP_PASSWORD` for scripts, else a
prompt on the terminal. The password is never echoed, printed or logged.

Exports need an account and are audited: `logged_in_store` opens the database and logs in
(`--mock` reads the demo database as its demo account); a database without any account cannot
export, as there is nobody to audit.
"""

from __future__ import annotations

import getpass
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from fesapp.errors import UsageError

USER_ENV = "FESAPP_USER"
PASSWORD_ENV = "FESAPP_PASSWORD"


def login(store, why: str = "a login"):  # (fesapp.store.Store, str) -> fesapp.store.Actor
    """The Actor of a successful login; UsageError (one line) otherwise. `why` completes
    "... needs <why>" in the messages, e.g. "an admin's login"."""
    from fesapp.store import AuthError

    username, password = os.environ.get(USER_ENV), os.environ.get(PASSWORD_ENV)
    if not (username and password):
        if not sys.stdin.isatty():
            raise UsageError(
                f"this needs {why}: set {USER_ENV} and {PASSWORD_ENV} (no terminal to ask on)"
            )
        try:
            username = input(f"{why[0].upper()}{why[1:]} is needed. User name: ").strip()
            password = getpass.getpass("Password: ")
        except EOFError:
            raise UsageError(f"this needs {why}; no login given") from None
    try:
        return store.authenticate(username, password)
    except AuthError as exc:
        raise UsageError(f"login failed: {exc.ui_message}") from None


def export_login(store):  # -> fesapp.store.Actor
    """The exporting actor: a database without accounts cannot export (nobody to audit)."""
    from fesapp.store import Actor

    with store.unit_of_work(Actor.system("cli-login")) as repo:
        if not repo.list_therapists():
            raise UsageError(
                "exports need an account and this database has none: "
                "create one with `fesapp user add NAME --role therapist`"
            )
    return login(store, "a login to export")


@contextmanager
def logged_in_store(
    url: str | None, mock: bool, *, create: bool = True, hint: str = ""
) -> Iterator[tuple[object, object]]:
    """(store, actor): the demo database as its demo account with `mock`, else a login.
    With `create=False` a missing database is refused and nothing is created; `hint` is added
    to that message. A SQLite file that cannot be written is opened read-only (exports then
    keep their audit record beside the files, see `read_only_note`)."""
    from fesapp.store import StoreError, open_store

    if mock:
        if url is not None:
            raise UsageError("give either --db or --mock, not both")
        from fesapp.demo import demo_url, open_demo_store

        try:
            if not create:  # refuses a missing demo database without creating it
                open_store(demo_url(), create=False, read_only=None).close()
            store, actor, _ = open_demo_store(read_only=None)
        except StoreError as exc:
            raise UsageError(f"{exc}{hint}") from exc
    else:
        try:
            store = open_store(url, create=create, read_only=None)  # a read-only copy reads
        except StoreError as exc:
            raise UsageError(f"{exc}{hint}") from exc
        try:
            actor = export_login(store)
        except BaseException:
            store.close()
            raise
    try:
        yield store, actor
    finally:
        store.close()


def read_only_note(store, out_dir: str) -> None:
    """On stderr: where the audit record of an export from a read-only database went."""
    if getattr(store, "read_only", False):
        from pathlib import Path

        from fesapp.report.patient_export import READ_ONLY_AUDIT

        print(
            f"note: {store.url} is read-only: the audit record of this export is in "
            f"{Path(out_dir) / READ_ONLY_AUDIT}, not in the database",
            file=sys.stderr,
        )
