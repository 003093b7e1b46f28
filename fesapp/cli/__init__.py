"""The `fesapp` command: thin subcommands over the same library calls the tests use.

Each subcommand lives in its own module of this package and exposes
`register(subparsers) -> None`, which adds its parser and sets `func(args) -> int`.
Modules keep heavy imports inside their functions so that `fesapp --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from fesapp.errors import UsageError

__all__ = ["SUBCOMMANDS", "UsageError", "build_parser", "main"]

# Order is the order shown in --help.
SUBCOMMANDS: tuple[str, ...] = (
    "tui",
    "simulate",
    "session",
    "export",
    "report",
    "patient",
    "bank",
    "db",
    "user",
    "mock_devices",
    "rig",
    "bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fesapp",
        description="FES upper-limb rehabilitation with multiple-model iterative learning control.",
    )
    from fesapp import __version__

    parser.add_argument("--version", action="version", version=f"fesapp {__version__}")
    from fesapp.cli.tui import add_options

    add_options(parser)  # `fesapp [--mock] [--db URL]` opens the TUI
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"fesapp.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; never a traceback: usage and store errors are one line (exit 2),
    Ctrl+C exits 130, and anything unexpected is an internal error (one line naming the log
    file with the traceback, exit `crash.EXIT_INTERNAL`)."""
    from fesapp.cli import crash

    command = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        command = getattr(args, "command", None)
        return _dispatch(args)
    except KeyboardInterrupt:
        # a running session was already stored as aborted by its own `finally`
        print("fesapp: interrupted", file=sys.stderr)
        return crash.EXIT_INTERRUPTED
    except Exception as exc:
        return crash.report_internal_error(exc, command)


def _dispatch(args: argparse.Namespace) -> int:
    func = getattr(args, "func", None)
    if func is None:  # no subcommand: the therapist's UI
        from fesapp.cli.tui import run as func
    top_db = getattr(args, "top_db", None)
    if top_db is not None:
        if getattr(args, "db", None) not in (None, top_db):
            print("fesapp: error: --db given twice with different URLs", file=sys.stderr)
            return 2
        if not hasattr(args, "db") and func.__module__ not in ("fesapp.cli.tui",):
            print(f"fesapp: error: {args.command} takes no --db", file=sys.stderr)
            return 2
        args.db = top_db
    try:
        return int(func(args) or 0)
    except UsageError as exc:
        print(f"fesapp: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        # A store error carries a message for the user by design (fesapp.store.errors); one a
        # subcommand did not wrap must still not become a traceback. Anything else is a bug.
        from fesapp.store import StoreError

        if isinstance(exc, StoreError):
            print(f"fesapp: error: {exc}", file=sys.stderr)
            return 2
        raise
