"""`fesapp db upgrade|check [--db URL]`: migrate the store, or report its revision and integrity."""

from __future__ import annotations

import argparse

from fesapp.errors import UsageError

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
        "check",
        help="report schema revision (current vs head) and integrity, mark sessions left "
        "running by a dead process as interrupted and list them; exit 1 if not ok",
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
    ok = st.ok
    if st.current == st.head:
        _report_sessions(args.db)
        ok = _report_demo_account(args.db) and ok
        ok = _report_limits(args.db) and ok
    print("status:    ok" if ok else "status:    NOT OK")
    return 0 if ok else 1


def _report_demo_account(url: str | None) -> bool:
    """False if an active account with the public demo password is in a non-demo database
    (older fesapp versions could put it there, issue 12 item 6)."""
    from argon2.exceptions import VerificationError

    from fesapp.demo import DEMO_PASSWORD, is_demo_database
    from fesapp.store import StoreError, open_store

    try:
        with open_store(url, migrate=False, create=False, read_only=None) as store:
            if is_demo_database(store):
                print("accounts:  demo database (public demo account; never for patients)")
                return True
            with store.unit_of_work(store_actor()) as repo:
                public = []
                for t in repo.list_therapists():
                    try:
                        if t.active and store.hasher.verify(t.password_hash, DEMO_PASSWORD):
                            public.append(t.username)
                    except (VerificationError, ValueError):
                        pass
    except StoreError as exc:
        print(f"accounts:  not checked ({exc})")
        return True
    for name in public:
        print(
            f"accounts:  {name!r} has the public demo password: disable it "
            f"(`fesapp user disable {name}`) or set a new one"
        )
    return not public


def _report_limits(url: str | None) -> bool:
    """False if a patient's current safety limits break today's bounds (saved by an older
    fesapp): such a patient cannot start a session. One line per field, with the fix."""
    from fesapp.store import StoreError, open_store
    from fesapp.store.limit_check import current_limit_problems

    try:
        with (
            open_store(url, migrate=False, create=False, read_only=None) as store,
            store.unit_of_work(store_actor()) as repo,
        ):
            problems = current_limit_problems(repo.db)
    except StoreError as exc:
        print(f"limits:    not checked ({exc})")
        return True
    if not problems:
        print("limits:    every patient's limits are within today's bounds")
    for problem in problems:
        print(f"limits:    {problem.sentence()}")
    return not problems


def _report_sessions(url: str | None) -> None:
    """Mark sessions of dead processes interrupted (the only write of `db check`, and only on
    a database identified as fesapp's at the head revision) and list what is still running."""
    from sqlalchemy import select

    from fesapp.store import StoreError, open_store
    from fesapp.store.models import TherapySession
    from fesapp.store.statuses import RUNNING

    try:
        with open_store(url, migrate=False, create=False, read_only=None) as store:
            marked = store.interrupted
            read_only = store.read_only
            with store.unit_of_work(store_actor()) as repo:
                running = list(
                    repo.db.scalars(select(TherapySession).where(TherapySession.status == RUNNING))
                )
                live = [(s.id, s.owner_host, s.owner_pid) for s in running]
    except StoreError as exc:
        print(f"sessions:  not checked ({exc})")
        return
    if marked:
        ids = ", ".join(str(i) for i in marked)
        print(
            f"sessions:  {len(marked)} left running by a process that is gone, now "
            f"marked interrupted: {ids}"
        )
    for sid, host, pid in live:
        print(f"sessions:  session {sid} is running (process {pid} on {host})")
    if read_only and live:
        print("sessions:  the database is read-only: sessions of dead processes were not marked")
    if not marked and not live:
        print("sessions:  none running")


def store_actor():  # -> fesapp.store.Actor
    """The system actor of a command run by this operating-system user."""
    import getpass
    import os

    from fesapp.store import Actor

    try:
        who = getpass.getuser()
    except (KeyError, OSError):
        who = f"uid{os.getuid()}"
    return Actor.system(f"cli:{who}"[:56])
