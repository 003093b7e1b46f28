"""`fesapp db upgrade|check [--db URL]`: migrate the store, or report its revision and integrity."""

from __future__ import annotations

import argparse

from fesapp.cli import UsageError

DB_HELP = "database URL (default: $FESAPP_DB, else fesapp.db in the user data directory)"


def add_db_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", metavar="URL", default=None, help=DB_HELP)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("db", help="migrate or check the clinical database")
    sub = parser.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="migrate the database to the newest schema")
    add_db_option(up)
    up.set_defaults(func=run_upgrade)
    check = sub.add_parser(
        "check", help="report schema revision (current vs head) and integrity; exit 1 if not ok"
    )
    add_db_option(check)
    check.set_defaults(func=run_check)


def run_upgrade(args: argparse.Namespace) -> int:
    from fesapp.store import StoreError, status, upgrade

    try:
        upgrade(args.db)
        st = status(args.db)
    except StoreError as exc:
        raise UsageError(str(exc)) from exc
    print(f"{st.url}: at revision {st.current} (head)")
    return 0


def run_check(args: argparse.Namespace) -> int:
    from fesapp.store import StoreError, status

    try:
        st = status(args.db)
    except StoreError as exc:
        raise UsageError(str(exc)) from exc
    if st.current == st.head:
        revision = f"{st.current} (head, up to date)"
    elif st.current is None:
        revision = f"none: the database is empty or not migrated (head is {st.head})"
    else:
        revision = f"{st.current}, head is {st.head}: run `fesapp db upgrade`"
    print(f"database:  {st.url}")
    print(f"revision:  {revision}")
    print(f"integrity: {st.integrity}")
    if st.file_mode is not None:
        private = "owner only" if st.file_mode & 0o077 == 0 else "READABLE BY OTHERS: chmod 600"
        print(f"file mode: {st.file_mode:04o} ({private})")
    print("status:    ok" if st.ok else "status:    NOT OK")
    return 0 if st.ok else 1
