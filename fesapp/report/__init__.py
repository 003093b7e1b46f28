"""Session reports and exports (HTML, PDF, CSV, JSON) from stored data only.

Public API:
- `export_session(store, actor, session_id, fmt, out_dir, progress=None) -> list[Path]`
- `load_report(store, actor, session_id) -> SessionReport`; `build_report(session)` from a
  session loaded with `Repository.load_session`; `write_report(report, fmt, out_dir, progress)`.
- `export_patient(store, actor, code, fmt, out_dir, progress=None) -> list[Path]`: the patient's
  progress across sessions (`fesapp.report.progress`, `.dose`); `load_progress(store, actor, code)`.
- Every export checks that the actor may open the patient and writes an audit row.
- `FORMATS`; errors `ExportError` > `UnknownSession`, `UnknownFormat`, `OutputNotWritable`,
  `UnknownPatient`, `ExportRefused`.
- The report model (`SessionReport`, `TrialReport`, `Summary`, ...) in `fesapp.report.model`,
  built by `fesapp.report.build`.

Set SOURCE_DATE_EPOCH for byte-identical exports of the same stored session.
"""

from fesapp.report.build import build_report
from fesapp.report.export import (
    FORMATS,
    UnknownFormat,
    UnknownSession,
    export_session,
    load_report,
    write_report,
)
from fesapp.report.model import SessionReport, TrialReport
from fesapp.report.output import ExportError, OutputNotWritable, Progress
from fesapp.report.patient_export import (
    ExportRefused,
    UnknownPatient,
    export_patient,
    load_progress,
)

__all__ = [
    "FORMATS",
    "ExportError",
    "ExportRefused",
    "OutputNotWritable",
    "Progress",
    "SessionReport",
    "TrialReport",
    "UnknownFormat",
    "UnknownPatient",
    "UnknownSession",
    "build_report",
    "export_patient",
    "export_session",
    "load_progress",
    "load_report",
    "write_report",
]
