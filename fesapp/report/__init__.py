"""Session reports and exports (HTML, PDF, CSV, JSON) from stored data only.

Public API:
- `export_session(store, actor, session_id, fmt, out_dir, progress=None) -> list[Path]`
- `load_report(store, actor, session_id) -> SessionReport`; `build_report(session)` from a
  session loaded with `Repository.load_session`; `write_report(report, fmt, out_dir, progress)`.
- `FORMATS`; errors `ExportError` > `UnknownSession`, `UnknownFormat`, `OutputNotWritable`.
- The report model (`SessionReport`, `TrialReport`, `Summary`, ...) in `fesapp.report.model`.

Set SOURCE_DATE_EPOCH for byte-identical exports of the same stored session.
"""

from fesapp.report.export import (
    FORMATS,
    UnknownFormat,
    UnknownSession,
    export_session,
    load_report,
    write_report,
)
from fesapp.report.model import SessionReport, TrialReport, build_report
from fesapp.report.output import ExportError, OutputNotWritable, Progress

__all__ = [
    "FORMATS",
    "ExportError",
    "OutputNotWritable",
    "Progress",
    "SessionReport",
    "TrialReport",
    "UnknownFormat",
    "UnknownSession",
    "build_report",
    "export_session",
    "load_report",
    "write_report",
]
