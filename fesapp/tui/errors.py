"""What the terminal UI says when an action fails: the error's own sentence when fesapp raised
it on purpose for the user (a store refusal, a configuration the limits refuse, a stimulator
that does not answer, ...), else - a bug - one sentence naming what failed and the crash log that
holds the traceback, as the command line does (`fesapp: internal error ...`). Raw exception
text of an unexpected error is never shown: it means nothing to a therapist and may be long.
"""

from __future__ import annotations

import logging

from fesapp.crashlog import log_dir, write_crash_log

log = logging.getLogger("fesapp.tui")


def _expected_types() -> tuple[type[BaseException], ...]:
    # Imported here: the report and session packages are not needed to start the UI.
    from fesapp.report.output import ExportError
    from fesapp.session.user_errors import user_facing_errors
    from fesapp.tui.forms import FormError

    return (*user_facing_errors(), FormError, ExportError)


def is_expected(exc: BaseException) -> bool:
    """True for the errors whose message was written for the user."""
    return isinstance(exc, _expected_types())


def unexpected_error(what: str, exc: BaseException) -> str:
    """Log `exc` with its traceback in the crash log; the sentence to show: `what` (e.g. "The
    real-time process could not start") and where the details are."""
    log.error("%s", what, exc_info=exc)
    try:
        path = write_crash_log(exc, "tui")
    except (OSError, ValueError):
        return f"{what}. The details could not be written to {log_dir()}."
    return f"{what}. Details were written to {path}."


def error_message(what: str, exc: BaseException, expected: str = "{}") -> str:
    """The sentence for a failed action: for an expected error its own message, put into
    `expected` (e.g. "Re-arm refused: {}") and capitalised; else `unexpected_error(what, exc)`."""
    if is_expected(exc):
        text = expected.format(" ".join(str(exc).split()) or type(exc).__name__)
        return text[0].upper() + text[1:]
    return unexpected_error(what, exc)


def export_failure(exc: BaseException, folder: object) -> str:
    """The sentence for an export that failed: a folder's own error (the user's to fix) in its
    own words, anything else through `error_message`."""
    if isinstance(exc, OSError):
        why = exc.strerror or type(exc).__name__
        return f"Export failed: {exc.filename or folder}: {why}."
    return error_message("The export failed", exc, "Export failed: {}")
