"""CSV cells that a spreadsheet would run as formulas are neutralised (issue 12, item 10).

OWASP "CSV Injection": a cell starting with = + - @ (or tab / CR) is a formula in Excel,
LibreOffice and Google Sheets; a leading apostrophe makes it text. Numbers are left alone.
"""

from __future__ import annotations

import csv
import io

import pytest

from fesapp.report import export_session
from fesapp.report.csvfile import text_cell
from fesapp.store import EventRecord, open_store
from fesapp.store.models import Patient
from tests.store.factories import FAST_HASHER, PASSWORD, SYSTEM, example_limits, make_trial

HOSTILE = '=HYPERLINK("http://x.example/?"&A1,"click")'


@pytest.mark.parametrize(
    ("value", "cell"),
    [
        ("=1+1", "'=1+1"),
        ("+1", "'+1"),
        ("-2+3", "'-2+3"),
        ("@SUM(A1)", "'@SUM(A1)"),
        ("\t=1", "'\t=1"),
        ("\r=1", "'\r=1"),
        ("P-017", "P-017"),
        ("e-stop", "e-stop"),
    ],
)
def test_text_cell(value: str, cell: str) -> None:
    assert text_cell(value) == cell


def _rows(path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def test_a_formula_in_code_reason_or_detail_is_exported_as_text(tmp_path) -> None:
    with open_store(f"sqlite:///{tmp_path / 's.db'}", hasher=FAST_HASHER) as store:
        with store.unit_of_work(SYSTEM) as repo:
            repo.create_therapist("tess", PASSWORD, "therapist")
            # a code stored before codes were validated
            patient = Patient(code=HOSTILE, created_at=repo.now())
            repo.db.add(patient)
            repo.db.flush()
            repo.set_limits(patient.id, example_limits())
        actor = store.authenticate("tess", PASSWORD)
        with store.unit_of_work(actor) as repo:
            session = repo.start_session(patient.id, {"task": "reach"})
            repo.add_trial(
                session.id, make_trial(0, status="aborted", abort_reason="@SUM(A1) reached")
            )
            repo.add_event(session.id, EventRecord("note", {}))
            repo.end_session(session.id)
        paths = export_session(store, SYSTEM, session.id, "csv", tmp_path / "out")
    by_name = {p.name.rsplit("-", 1)[-1]: p for p in paths}
    trials = _rows(by_name["trials.csv"])
    events = _rows(by_name["events.csv"])
    assert trials[0]["patient_code"] == "'" + HOSTILE
    assert trials[0]["abort_reason"] == "'@SUM(A1) reached"
    assert events[0]["patient_code"] == "'" + HOSTILE
    signals = _rows(by_name["signals.csv"])
    negatives = [r["reference_deg"] for r in signals if r["reference_deg"].startswith("-")]
    assert negatives and all(float(v) < 0 for v in negatives)  # numbers stay numbers
