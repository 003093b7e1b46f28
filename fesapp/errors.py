"""Errors every layer may raise and every front end knows how to show."""


class UsageError(Exception):
    """A user-facing error: printed without a traceback, exit code 2 (`fesapp.cli.main`).

    Raised by the command line and by what it wraps (the benchmarks), so it lives below both;
    `fesapp.cli.UsageError` is this class."""
