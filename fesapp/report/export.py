"""Export one stored session: `export_session(store, actor, session_id, fmt, out_dir)`.

The library call behind `fesapp export` and the TUI. Reads the session with
`Repository.load_session` (which never reads the identity table), builds the report model and
writes the files of one format atomically into `out_dir` (created if missing).
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from fesapp.report import csvfile, htmlfile, jsonfile, pdffile
from fesapp.report.build import build_report
from fesapp.report.model import SessionReport
from fesapp.report.output import ExportError, Progress, Steps, prepare_directory
from fesapp.report.record import clinical_record
from fesapp.report.render import ReproducibilityError, generated_at
from fesapp.store import Actor, NotFound, Store

WRITERS: dict[str, ModuleType] = {
    "html": htmlfile,
    "pdf": pdffile,
    "csv": csvfile,
    "json": jsonfile,
}
FORMATS: tuple[str, ...] = tuple(WRITERS)


class UnknownSession(ExportError):
    """No session with that id in the store."""


class UnknownFormat(ExportError):
    """A format other than those of FORMATS."""


def _check_format(fmt: str) -> ModuleType:
    writer = WRITERS.get(fmt) if isinstance(fmt, str) else None
    if writer is None:
        raise UnknownFormat(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return writer


def load_report(store: Store, actor: Actor, session_id: int) -> SessionReport:
    """The report model of a stored session (UnknownSession if there is none)."""
    if isinstance(session_id, bool) or not isinstance(session_id, int):
        raise UnknownSession(f"a session id is a whole number, got {session_id!r}")
    with store.unit_of_work(actor) as repo:
        try:
            session = repo.load_session(session_id)
        except NotFound as exc:
            raise UnknownSession(f"session {session_id} does not exist in {store.url}") from exc
        record = clinical_record(
            session.events,
            repo.list_ratings(session_id),
            repo.get_session_record(session_id),
            session.patient.comfort_limit,
        )
        return build_report(session, record)


def write_report(
    report: SessionReport, fmt: str, out_dir: Path | str, progress: Progress | None = None
) -> list[Path]:
    """Write `report` as `fmt` into `out_dir`; returns the files written."""
    writer = _check_format(fmt)
    out = prepare_directory(out_dir)
    try:
        generated_at()  # a bad SOURCE_DATE_EPOCH fails before any work
    except ReproducibilityError as exc:
        raise ExportError(str(exc)) from exc
    tracker = Steps(writer.steps(report), progress)
    return writer.write(report, out, tracker)


def export_session(
    store: Store,
    actor: Actor,
    session_id: int,
    fmt: str,
    out_dir: Path | str,
    progress: Progress | None = None,
) -> list[Path]:
    """Export session `session_id` as `fmt` (html, pdf, csv or json) into `out_dir`.

    Returns the paths written (`session-<id>.html|.pdf|.json`, or for csv
    `session-<id>-trials.csv`, `-signals.csv`, `-events.csv`). `progress(done, total, what)` is
    called after each step (each figure, page or file). Every export is audited (who, what,
    where); an archived patient's sessions only an admin may export. Raises UnknownFormat,
    UnknownSession, OutputNotWritable, ExportRefused (all ExportError) with a message for the
    user.
    """
    from fesapp.report.patient_export import audit_export, check_may_export_session

    _check_format(fmt)
    prepare_directory(out_dir)  # before reading: a bad directory fails fast
    report = load_report(store, actor, session_id)
    check_may_export_session(store, actor, session_id)
    paths = write_report(report, fmt, out_dir, progress)
    audit_export(store, actor, "session", session_id, fmt, out_dir, paths)  # who, what, where
    return paths
