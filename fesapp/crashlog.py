"""The private log of errors fesapp did not expect (bugs), shared by the command line and the
terminal UI: both tell the user one sentence naming this file, never the exception text.

The log is `internal-errors.log` in `$FESAPP_LOG_DIR`, else platformdirs' `user_log_dir("fesapp")`
(e.g. ~/.local/state/fesapp/log on Linux); the folder is created 0700 and the file 0600, as it
may hold pseudonym codes or database paths. Each entry is appended with its UTC time, so earlier
crashes are kept.
"""

from __future__ import annotations

import datetime as dt
import os
import traceback
from pathlib import Path

LOG_DIR_ENV = "FESAPP_LOG_DIR"
LOG_NAME = "internal-errors.log"


def log_dir() -> Path:
    configured = os.environ.get(LOG_DIR_ENV)
    if configured:
        return Path(configured).expanduser()
    from platformdirs import user_log_dir

    return Path(user_log_dir("fesapp"))


def write_crash_log(exc: BaseException, command: str | None) -> Path:
    """Append the traceback of `exc` to the crash log; returns the file (OSError if it cannot
    be written)."""
    folder = log_dir()
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = folder / LOG_NAME
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    with os.fdopen(fd, "a", encoding="utf-8") as f:
        from fesapp import __version__

        stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        # the subcommand's name only: argv may hold a database URL with a password
        f.write(f"--- {stamp} fesapp {__version__} command={command or 'tui'} pid={os.getpid()}\n")
        f.write("".join(traceback.format_exception(exc)))
    return path
