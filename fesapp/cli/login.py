"""Who exports: a login on the command line (exports need an account and are audited).

When the database has accounts, the user logs in: from FESAPP_USER and FESAPP_PASSWORD (for
scripts), else asked on the terminal. `--mock` reads the demo database as its demo account. A
database without any account cannot export: there is nobody to audit.
"""

from __future__ import annotations

import getpass
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from fesapp.cli import UsageError

USER_ENV, PASSWORD_ENV = "FESAPP_USER", "FESAPP_PASSWORD"


def _ask(prompt: str) -> str:
    print(prompt, end="", file=sys.stderr, flush=True)
    line = sys.stdin.readline()
    if not line:
        raise UsageError("login cancelled")
    return line.rstrip("\n")


def login(store):  # -> fesapp.store.Actor
    """The logged-in actor, or UsageError (nothing has been read or written yet)."""
    from fesapp.store import Actor, AuthError

    with store.unit_of_work(Actor.system("cli-login")) as repo:
        if not repo.list_therapists():
            raise UsageError(
                "exports need an account and this database has none: "
                "create one with `fesapp user add NAME --role therapist`"
            )
    user, password = os.environ.get(USER_ENV), os.environ.get(PASSWORD_ENV)
    if not user or password is None:
        if not sys.stdin.isatty():
            raise UsageError(
                f"exports need a login: set {USER_ENV} and {PASSWORD_ENV}, "
                "or run in a terminal to be asked"
            )
        user = user or _ask("fesapp user: ")
        password = getpass.getpass("password: ", stream=sys.stderr)
    try:
        return store.authenticate(user, password)
    except AuthError as exc:
        raise UsageError(f"login refused: {exc.ui_message}") from None


@contextmanager
def logged_in_store(url: str | None, mock: bool) -> Iterator[tuple[object, object]]:
    """(store, actor): the demo database as its demo account with `mock`, else a login."""
    from fesapp.store import StoreError, open_store

    if mock:
        if url:
            raise UsageError("give either --db or --mock, not both")
        from fesapp.demo import open_demo_store

        try:
            store, actor, _ = open_demo_store()
        except StoreError as exc:
            raise UsageError(str(exc)) from exc
    else:
        try:
            store = open_store(url)
        except StoreError as exc:
            raise UsageError(str(exc)) from exc
        try:
            actor = login(store)
        except BaseException:
            store.close()
            raise
    try:
        yield store, actor
    finally:
        store.close()
