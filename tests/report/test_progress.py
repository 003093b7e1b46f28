"""The patient progress report from a fixed three-session store: values, formats, golden JSON,
byte stability, pseudonymity, permission and audit of every export."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from fesapp.report import ExportError
from fesapp.report.patient_export import ExportRefused, UnknownPatient, export_patient
from fesapp.report.patient_export import load_progress as load
from fesapp.report.render import GENERATOR
from fesapp.store import Actor
from tests.report.builders import BANK, CODE, IDENTITY_NAME, TS, signals
from tests.report.progress_builders import ProgressFixture, build_progress
from tests.store.factories import PASSWORD, SYSTEM

EPOCH = "1767225600"
GOLDEN = Path(__file__).parent / "golden" / "patient-P-042-progress.json"
UPDATE = os.environ.get("FESAPP_UPDATE_GOLDEN") == "1"
NAMES = {
    "json": ["patient-P-042-progress.json"],
    "csv": ["patient-P-042-progress.csv", "patient-P-042-ratings.csv"],
    "html": ["patient-P-042-progress.html"],
    "pdf": ["patient-P-042-progress.pdf"],
}


@pytest.fixture(scope="module")
def fx(tmp_path_factory) -> ProgressFixture:
    f = build_progress(tmp_path_factory.mktemp("progress") / "store.db")
    yield f
    f.store.close()


def _rms_deg(a, b) -> float:
    a, b = np.asarray(a, float)[:, 0], np.asarray(b, float)[:, 0]
    return math.degrees(math.sqrt(float(np.mean((a - b) ** 2))))


def test_values_per_session_from_the_stored_trials(fx) -> None:
    _, p = load(fx.store, fx.actor, CODE)
    assert p.patient_code == CODE and p.comfort_limit == 7
    assert [s.session_id for s in p.sessions] == fx.session_ids
    assert [s.date for s in p.sessions] == ["2026-03-01", "2026-03-03", "2026-03-08"]
    for n, s in enumerate(p.sessions):
        selected = 0 if n == 0 else 3
        T = BANK[selected][3]
        final = signals(3 + n, T, stimulate=True)
        calib = signals(n, 45, stimulate=False)
        assert s.final_trial == 3
        assert s.voluntary_error_deg == pytest.approx(_rms_deg(final["reference"], calib["angle"]))
        assert s.final_error_deg == pytest.approx(_rms_deg(final["reference"], final["angle"]))
        assert s.voluntary_error_intent_deg is None  # no intention stored for these
        assert (s.k, s.T_s) == (BANK[selected][2], pytest.approx(T * TS))
        stim = [signals(i + n, T, stimulate=True) for i in (1, 2, 3)]
        assert s.dose.stimulated_repetitions == 3
        on = sum(int((x["pulse_width_us"] > 0).any(axis=1).sum()) for x in stim)
        assert s.dose.stimulated_time_s == pytest.approx(on * TS)
        for j, ch in enumerate(s.dose.channels):
            nc = sum(
                float((x["pulse_width_us"][:, j] * 1.0 * x["current_ma"][:, j]).sum()) for x in stim
            )
            assert ch.channel == j + 1
            assert ch.charge_uc == pytest.approx(nc * 25.0 * TS / 1000)
        assert s.dose.max_pulse_width_us == max(int(x["pulse_width_us"].max()) for x in stim)
        assert s.dose.max_current_ma == 20
    first, second, third = p.sessions
    assert [r.rating for r in first.ratings] == [2, 3, None]
    assert (first.comfort_max, first.comfort_mean) == (3, 2.5)
    assert (second.comfort_max, second.comfort_warnings) == (8, 1)
    assert first.chart is not None and first.chart.side == "left" and third.chart is None


def test_progress_improves_as_built(fx) -> None:
    """The fixture's patient does better session by session: the report must show it."""
    _, p = load(fx.store, fx.actor, CODE)
    vol = [s.voluntary_error_deg for s in p.sessions]
    assert vol[0] > vol[1] > vol[2]


@pytest.fixture(scope="module")
def exports(fx, tmp_path_factory) -> dict[str, dict[str, bytes]]:
    runs: dict[str, dict[str, bytes]] = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        for run in ("a", "b"):
            out = tmp_path_factory.mktemp(f"progress-{run}")
            for fmt in NAMES:
                for path in export_patient(fx.store, fx.actor, CODE, fmt, out):
                    runs.setdefault(run, {})[path.name] = path.read_bytes()
    return runs


def test_every_format_and_byte_stable(exports) -> None:
    assert sorted(exports["a"]) == sorted(n for names in NAMES.values() for n in names)
    for name, data in exports["a"].items():
        assert data == exports["b"][name], f"{name} differs between two exports"
        assert IDENTITY_NAME.encode() not in data, name
        assert CODE.encode() in data or name.endswith(".pdf"), name


def test_golden_json(exports) -> None:
    data = exports["a"]["patient-P-042-progress.json"].replace(
        GENERATOR.encode(), b"fesapp <version>"
    )
    if UPDATE:
        GOLDEN.write_bytes(data)
    assert GOLDEN.exists(), f"{GOLDEN} missing: run with FESAPP_UPDATE_GOLDEN=1 and review it"
    assert data == GOLDEN.read_bytes()
    doc = json.loads(data)
    assert doc["export"]["generated_at"] == "2026-01-01T00:00:00+00:00"
    assert len(doc["sessions"]) == 3


def test_csv_rows_and_formula_guard(exports) -> None:
    rows = list(csv.DictReader(io.StringIO(exports["a"]["patient-P-042-progress.csv"].decode())))
    assert [r["session_id"] for r in rows] == ["1", "2", "3"]
    assert all(r["k"] and r["final_error_deg"] and r["charge_uc_ch2"] for r in rows)
    assert rows[0]["notes"].startswith("'=cmd")  # never a live spreadsheet formula
    ratings = list(csv.DictReader(io.StringIO(exports["a"]["patient-P-042-ratings.csv"].decode())))
    assert [(r["session_id"], r["trial_index"], r["rating"]) for r in ratings][:3] == [
        ("1", "1", "2"),
        ("1", "2", "3"),
        ("1", "3", ""),
    ]


def test_html_shows_degrees_dates_and_notes(exports) -> None:
    html = exports["a"]["patient-P-042-progress.html"].decode()
    for text in ("Voluntary-only error [deg]", "2026-03-08", "ended early: discomfort",
                 "burning under the distal electrode", "data:image/png;base64,"):  # fmt: skip
        assert text in html, text
    assert "<script" not in html


def test_every_export_is_audited(fx, tmp_path) -> None:
    with fx.store.unit_of_work(SYSTEM) as repo:
        before = len(repo.audit_entries("export"))
    paths = export_patient(fx.store, fx.actor, CODE, "json", tmp_path)
    with fx.store.unit_of_work(SYSTEM) as repo:
        rows = repo.audit_entries("export")
        patient_id = repo.get_patient_by_code(CODE).id
    assert len(rows) == before + 1
    row = rows[-1]
    assert (row.actor, row.actor_id, row.entity_id, row.field) == (
        "tess",
        fx.actor.therapist_id,
        patient_id,
        "patient_report",
    )
    assert json.loads(row.new_value) == {
        "format": "json",
        "out_dir": str(tmp_path.resolve()),
        "files": [p.name for p in paths],
    }


def test_session_export_is_audited_too(fx, tmp_path) -> None:
    from fesapp.report import export_session

    export_session(fx.store, fx.actor, fx.session_ids[0], "csv", tmp_path)
    with fx.store.unit_of_work(SYSTEM) as repo:
        row = repo.audit_entries("export", fx.session_ids[0])[-1]
    assert (row.actor, row.field) == ("tess", "session_report")
    assert len(json.loads(row.new_value)["files"]) == 4


def test_unknown_patient_and_format(fx, tmp_path) -> None:
    with pytest.raises(UnknownPatient, match="no patient with code 'NOPE'"):
        export_patient(fx.store, fx.actor, "NOPE", "json", tmp_path / "x")
    with pytest.raises(ExportError, match="unknown report format 'xml'"):
        export_patient(fx.store, fx.actor, CODE, "xml", tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_archived_patient_is_refused_to_a_therapist(tmp_path) -> None:
    f = build_progress(tmp_path / "store.db")
    try:
        with f.store.unit_of_work(f.actor) as repo:
            repo.archive_patient(repo.get_patient_by_code(CODE).id)
        out = tmp_path / "out"
        with pytest.raises(ExportRefused, match="archived"):
            export_patient(f.store, f.actor, CODE, "json", out)
        from fesapp.report import export_session

        with pytest.raises(ExportRefused, match="archived"):
            export_session(f.store, f.actor, f.session_ids[0], "json", out)
        assert not list(out.iterdir())
        with f.store.unit_of_work(SYSTEM) as repo:
            assert repo.audit_entries("export") == []
            repo.create_therapist("ada", PASSWORD, "admin")
        admin: Actor = f.store.authenticate("ada", PASSWORD)
        assert [p.name for p in export_patient(f.store, admin, CODE, "json", out)] == NAMES["json"]
    finally:
        f.store.close()


def test_progress_follows_the_patients_own_effort_k_not_the_grid_candidates(fixed) -> None:
    """Clinical mode stores the k shown after each trial (migration 0005): across sessions the
    progress follows that k (issue 13: the selected candidate's k can be far from it), flagged
    when the data did not determine it."""
    import dataclasses

    from fesapp.report.progress import PatientProgress, session_progress
    from fesapp.report.progress_doc import rows

    with fixed.store.unit_of_work(fixed.actor) as repo:
        session = repo.load_session(fixed.session_id)
        p = session_progress(session, [], None)
        assert session.candidates[3].k == 0.5  # the selected candidate's k differs
    assert (p.k, p.k_uncertain) == (0.3125, False)  # builders.EFFORT: trial 5
    unsure = dataclasses.replace(p, k=1.15, k_uncertain=True)
    (row,) = rows(PatientProgress("P-042", 7, False, (unsure,)))
    assert "1.15 uncertain" in row
