"""Logging in from the command line: `FESAPP_USER` and `FESAPP_PASSWORD` for scripts, else a
prompt on the terminal. The password is never echoed, printed or logged."""

from __future__ import annotations

import getpass
import os
import sys

from fesapp.cli import UsageError

USER_ENV = "FESAPP_USER"
PASSWORD_ENV = "FESAPP_PASSWORD"


def login(store, why: str):  # (fesapp.store.Store, str) -> fesapp.store.Actor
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
