"""The session export carries the therapist's record and the dose (issue 15 follow-up): comfort
ratings and notes, the comfort decision, the session chart, the dose (stimulated trials and
time, highest pulse width and current, delivered charge in uC) and the error and comfort
figures, in every format; the dose is recomputed here from the stored signals."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from fesapp.report import export_session
from fesapp.report.export import load_report
from fesapp.report.plots import figure_specs
from fesapp.report.tables import dose_table, record_table
from tests.report.builders import CHART, CONFIG, RATINGS, TS
from tests.report.conftest import EPOCH
from tests.report.pdftext import pdf_text


@pytest.fixture(scope="module")
def report(fixed):
    return load_report(fixed.store, fixed.actor, fixed.session_id)


def _stored(report) -> tuple[float, int, float, float, float]:
    """(delivered charge uC, stimulated trials, stimulated s, max us, max mA), by hand."""
    freq = CONFIG["stimulation"]["frequency_hz"]
    charge = reps = samples = 0
    top_pw = top_i = 0.0
    for t in report.trials:
        pw = t.signals["pulse_width_us"].astype(float)
        cur = t.signals["current_ma"].astype(float)
        charge += float((pw * cur).sum()) * freq * TS / 1000.0
        on = (pw > 0).any(axis=1)
        samples += int(on.sum())
        reps += bool(on.any())
        if on.any():
            top_pw, top_i = max(top_pw, pw[pw > 0].max()), max(top_i, cur[pw > 0].max())
    return charge, reps, samples * TS, top_pw, top_i


def test_the_dose_is_what_the_stored_signals_give(report):
    charge, reps, seconds, top_pw, top_i = _stored(report)
    d = report.dose
    assert d.total_charge_uc == pytest.approx(charge) and charge > 0
    assert d.stimulated_repetitions == reps
    assert (d.max_pulse_width_us, d.max_current_ma) == (top_pw, top_i)
    assert d.stimulated_time_s == pytest.approx(seconds)
    assert sum(t.dose.total_charge_uc for t in report.trials) == pytest.approx(charge)
    rows = dict(dose_table(report).rows)
    assert rows["total delivered charge"] == f"{charge:.4g} uC"
    assert rows["total stimulation time"] == f"{seconds:g} s"
    assert rows["stimulated trials"].startswith(f"{reps} (1, 2, 3, 4, 5)")
    assert rows["highest pulse width used"] == f"{top_pw:g} us"


def test_ratings_notes_decision_and_chart(report):
    rec = report.record
    assert [(r.trial_index, r.rating, r.note) for r in rec.ratings] == RATINGS
    assert rec.comfort_limit == 7 and rec.warnings == (3,)
    assert [(d.trial_index, d.decision, d.by) for d in rec.decisions] == [(3, "continue", "tess")]
    rows = dict(record_table(report).rows)
    assert rows["comfort ratings (0-10)"] == "3 rated, highest 8, mean 4.7; comfort limit 7"
    assert rows["trial 2"] == "skipped: patient talking"
    assert rows["therapist's notes"] == CHART["notes"]
    assert rows["skin after"] == "redness - faded within 10 min"
    assert [s.name for s in figure_specs(report)][-3:] == ["error", "stimulation", "comfort"]


def test_every_format_carries_the_record_and_the_dose(fixed, tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    files = {}
    for fmt in ("json", "csv", "html", "pdf"):
        for path in export_session(fixed.store, fixed.actor, fixed.session_id, fmt, tmp_path):
            files[path.name] = path.read_bytes()
    doc = json.loads(files["session-1.json"])
    charge = _stored(load_report(fixed.store, fixed.actor, fixed.session_id))[0]
    assert doc["dose"]["total_charge_uc"] == pytest.approx(charge)
    assert doc["clinical_record"]["chart"]["muscle"] == "triceps"
    by_trial = {t["trial_index"]: t for t in doc["trials"]}
    assert (by_trial[3]["comfort_rating"], by_trial[3]["comfort_note"]) == (8, "=tingling")
    trials = list(csv.DictReader(io.StringIO(files["session-1-trials.csv"].decode())))
    assert trials[3]["comfort_rating_nrs"] == "8" and trials[3]["comfort_note"] == "'=tingling"
    record = {r["item"]: r for r in csv.DictReader(io.StringIO(files["session-1-record.csv"]
                                                                .decode()))}  # fmt: skip
    assert float(record["total_delivered_charge"]["value"]) == pytest.approx(charge)
    assert record["total_delivered_charge"]["unit"] == "uC"
    assert record["chart.skin_after"]["value"] == "redness"
    html = files["session-1.html"].decode()
    for text in ("Stimulation dose", "Clinical record", "motor point", "patient talking",
                 'id="fig-error"', 'id="fig-comfort"', "delivered charge [uC]"):  # fmt: skip
        assert text in html, text
    assert "=tingling" in html and "<script" not in html
    pdf = pdf_text(files["session-1.pdf"])
    assert "Stimulation dose" in pdf and "Clinical record" in pdf and "triceps" in pdf


def test_a_session_without_record_or_frequency_says_so(report):
    import dataclasses

    from fesapp.report.dose import session_dose
    from fesapp.report.record import EMPTY_RECORD

    bare = dataclasses.replace(
        report, record=EMPTY_RECORD, dose=session_dose({}, [t.signals for t in report.trials])
    )
    rows = dict(dose_table(bare).rows)
    assert rows["total delivered charge"].startswith("not known")
    assert dict(record_table(bare).rows)["session chart"].startswith("no electrode placement")
    assert "comfort" not in [s.name for s in figure_specs(bare)]
    assert np.isfinite(bare.dose.stimulated_time_s)
