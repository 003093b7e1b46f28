"""What `fesapp` does with an exception no subcommand expected (a bug): one line for the user,
the traceback in the private crash log (`fesapp.crashlog`, shared with the terminal UI) for
whoever fixes it, and a distinct exit code.
"""

from __future__ import annotations

import sys

from fesapp.crashlog import LOG_DIR_ENV, LOG_NAME, log_dir, write_crash_log

__all__ = [
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "LOG_DIR_ENV",
    "LOG_NAME",
    "log_dir",
    "report_internal_error",
    "write_crash_log",
]

EXIT_INTERNAL = 70  # sysexits.h EX_SOFTWARE: distinct from usage errors (2) and aborts (3)
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what shells report for Ctrl+C


def report_internal_error(exc: BaseException, command: str | None) -> int:
    """One line on stderr naming the error and the log file; returns EXIT_INTERNAL."""
    what = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
    try:
        where = f"details written to {write_crash_log(exc, command)}"
    except (OSError, ValueError) as log_exc:
        where = f"the details could not be written to {log_dir()}: {log_exc}"
    print(f"fesapp: internal error: {what}; {where}", file=sys.stderr, flush=True)
    return EXIT_INTERNAL
