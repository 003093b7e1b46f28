"""`fesapp user add|passwd|disable|enable|list`: manage therapist accounts from a shell.

Passwords come from a prompt with confirmation (getpass, not echoed), or from the first line
of stdin with `--password-stdin` or when stdin is not a terminal (for scripts). A password is
never printed or logged.

Once any admin account exists, every command needs a login (`FESAPP_USER`/`FESAPP_PASSWORD`,
else a prompt): an admin's for everything, except that anyone may change their own password;
the changes are audited under that account. The one exception is the first admin of a database
without one (`user add NAME --role admin`), audited as the system actor `system:cli:<os user>`.
"""

from __future__ import annotations

import argparse
import getpass
import sys

from fesapp.cli.db import add_db_option, store_actor
from fesapp.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("user", help="manage therapist and admin accounts")
    sub = parser.add_subparsers(dest="user_command", metavar="ACTION", required=True)

    add = sub.add_parser("add", help="create an account")
    add.add_argument("name")
    add.add_argument("--role", choices=("therapist", "admin"), required=True)
    _password_option(add)
    add_db_option(add)
    add.set_defaults(func=run_add)

    passwd = sub.add_parser("passwd", help="set a new password (also lifts a lockout)")
    passwd.add_argument("name")
    _password_option(passwd)
    add_db_option(passwd)
    passwd.set_defaults(func=run_passwd)

    for action, text in (("disable", "disable an account"), ("enable", "enable an account")):
        p = sub.add_parser(action, help=text)
        p.add_argument("name")
        add_db_option(p)
        p.set_defaults(func=run_set_active, active=action == "enable")

    listing = sub.add_parser("list", help="list accounts")
    add_db_option(listing)
    listing.set_defaults(func=run_list)


def _password_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of stdin (implied when stdin is not a TTY)",
    )


def read_password(from_stdin: bool) -> str:
    if from_stdin or not sys.stdin.isatty():
        line = sys.stdin.readline()
        if not line:
            raise UsageError("no password on stdin")
        return line.removesuffix("\n").removesuffix("\r")
    first = getpass.getpass("New password: ")
    if getpass.getpass("Repeat password: ") != first:
        raise UsageError("the passwords do not match; nothing was changed")
    return first


def _run(
    args: argparse.Namespace,
    action,
    *,
    bootstrap: bool = False,
    create: bool = False,
    password_for: str | None = None,
) -> None:
    """`action(repo, password)` in one unit of work as the logged-in account, or, on a
    database without an admin and only with `bootstrap` (the first admin; listing), as the
    system actor. Only `create` makes a database that does not exist yet. With `password_for`
    (the account's name) a new password is read after the login and checked against the
    policy before anything is written."""
    from fesapp.cli.login import login
    from fesapp.store import StoreError, open_store
    from fesapp.store.accounts import check_password_policy
    from fesapp.store.identify import check_database

    def new_password() -> str | None:
        if password_for is None:
            return None
        password = read_password(args.password_stdin)
        check_password_policy(password, password_for)
        return password

    try:
        if check_database(args.db, create=create) in ("missing", "empty"):
            if not bootstrap:
                raise UsageError(_NO_ADMIN)
            password = new_password()  # before the database file is created
            with (
                open_store(args.db, create=create) as store,
                store.unit_of_work(store_actor()) as repo,
            ):
                action(repo, password)
            return
        with open_store(args.db, create=False) as store:
            with store.unit_of_work(store_actor()) as repo:
                has_admin = repo.has_admin()
            if has_admin:
                actor = login(store, "an admin's login")
            elif bootstrap:
                actor = store_actor()
            else:
                raise UsageError(_NO_ADMIN)
            password = new_password()
            with store.unit_of_work(actor) as repo:
                action(repo, password)
    except (StoreError, ValueError) as exc:
        raise UsageError(str(exc)) from exc


_NO_ADMIN = (
    "there is no admin account yet: create one first with `fesapp user add NAME --role admin`"
)


def run_add(args: argparse.Namespace) -> int:
    _run(
        args,
        lambda repo, password: repo.create_therapist(args.name, password, args.role),
        bootstrap=args.role == "admin",
        create=True,
        password_for=args.name.strip(),
    )
    print(f"created {args.role} {args.name}")
    return 0


def run_passwd(args: argparse.Namespace) -> int:
    _run(
        args,
        lambda repo, password: repo.set_password(args.name, password),
        password_for=args.name.strip(),
    )
    print(f"password of {args.name} changed")
    return 0


def run_set_active(args: argparse.Namespace) -> int:
    _run(args, lambda repo, _: repo.set_active(args.name, args.active))
    print(f"{args.name} {'enabled' if args.active else 'disabled'}")
    return 0


def run_list(args: argparse.Namespace) -> int:
    rows: list[tuple[str, str, str]] = []

    def collect(repo, _) -> None:
        repo.require_admin("list accounts")
        for t in repo.list_therapists():
            state = "active" if t.active else "disabled"
            if t.locked_until is not None and t.locked_until > repo.now():
                state += f", locked until {t.locked_until:%Y-%m-%d %H:%M} UTC"
            rows.append((t.username, t.role, state))

    _run(args, collect, bootstrap=True)
    if not rows:
        print("no accounts")
    width = max((len(r[0]) for r in rows), default=0)
    for name, role, state in rows:
        print(f"{name:<{width}}  {role:<9}  {state}")
    return 0
