"""`fesapp tui` (also plain `fesapp`): the therapist's terminal UI.

`--mock` opens the demo database (created and seeded on first use) with emulated devices, and
the UI says DEMO on every screen; otherwise the clinical database (`--db`, $FESAPP_DB or the
per-user default) with the real rig.
"""

from __future__ import annotations

import argparse
import sys


def add_options(parser: argparse.ArgumentParser, *, suppress: bool = False) -> None:
    default = argparse.SUPPRESS if suppress else None
    parser.add_argument(
        "--mock",
        action="store_true",
        default=argparse.SUPPRESS if suppress else False,
        help="demo database and emulated devices (says DEMO on every screen)",
    )
    # At top level the URL goes to `top_db`: a subcommand's own --db default would otherwise
    # overwrite it silently (argparse), and a command would act on another database.
    parser.add_argument(
        "--db",
        metavar="URL",
        default=default,
        help="database URL",
        dest="db" if suppress else "top_db",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("tui", help="the therapist's terminal UI (the default)")
    add_options(parser, suppress=True)  # the top-level --mock/--db stay valid after `tui`
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fesapp.errors import UsageError
    from fesapp.store import StoreError

    mock, url = getattr(args, "mock", False), getattr(args, "db", None)
    try:
        if mock:
            from fesapp.demo import DEMO_PASSWORD, DEMO_USERNAME, open_demo_store

            store, _, _ = open_demo_store(url)
            credentials: tuple[str, str] | None = (DEMO_USERNAME, DEMO_PASSWORD)
        else:
            from fesapp.demo import is_demo_database
            from fesapp.store import open_store

            store = open_store(url)
            credentials = None
            if is_demo_database(store):
                store.close()
                raise UsageError(
                    f"{store.url} is the demo database (its admin's password is public): "
                    "open it with `fesapp --mock`, never for patients"
                )
    except StoreError as exc:
        raise UsageError(f"cannot open the database: {exc}") from exc
    from fesapp.tui.app import run_tui

    try:
        crash = run_tui(store, mock=mock, demo_credentials=credentials, realtime=mock)
    finally:
        store.close()
    if crash is not None:  # the app stopped on a bug: one line, as for any command's bug
        from fesapp.cli.crash import EXIT_INTERNAL, log_dir

        error, log = crash
        where = f"details written to {log}" if log else f"details not written to {log_dir()}"
        print(
            f"fesapp: internal error: the terminal UI stopped ({type(error).__name__}); {where}",
            file=sys.stderr,
            flush=True,
        )
        return EXIT_INTERNAL
    return 0
