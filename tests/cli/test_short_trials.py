"""Issue 22: a trial cut short (the real-time process lost after 0 or 1 samples) is stored
as it was; every export format and the progress report read it (they once failed with
"cannot reshape array of size 0" in report/dose.py), and its delivered pulses count."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

import fesapp.cli
from fesapp.report.dose import by_sample, session_dose
from fesapp.store import TrialRecord
from tests.report.builders import BANK, CODE, CONFIG, THERAPIST, Candidate, build
from tests.store.factories import PASSWORD

LOST = "realtime-process"


def _short(n: int) -> dict[str, np.ndarray]:
    """What `rt_client.lost_trial` records for n samples: (n, 1) per channel signal."""
    return {
        "time_s": np.arange(n) * 0.01,
        "reference": np.full((n, 1), 0.1),
        "angle": np.full((n, 1), 0.05),
        "applied_input": np.full((n, 1), 0.5),
        "pulse_width_us": np.full((n, 1), 120, dtype=np.int64),
        "current_ma": np.full((n, 1), 20, dtype=np.int64),
        "voluntary_effort": np.full((n, 1), 0.02),
    }


@pytest.fixture(scope="module")
def url(tmp_path_factory) -> str:
    session = build(tmp_path_factory.mktemp("short") / "store.db")
    store, actor = session.store, session.actor
    with store.unit_of_work(actor) as repo:
        patient_id = repo.get_session(session.session_id).patient_id
        sid = repo.start_session(patient_id, CONFIG).id
        repo.store_bank(sid, [Candidate(*c) for c in BANK])
    began = dt.datetime(2026, 1, 2, 10, 0, tzinfo=dt.UTC)
    for index, n in enumerate((0, 1)):
        record = TrialRecord(
            trial_index=index,
            status="aborted",
            started_at=began,
            ended_at=began + dt.timedelta(seconds=1),
            signals=_short(n),
            selected_candidate=0,  # learning trials: drawn in the trial panels
            abort_reason=f"{LOST}: the real-time process stopped (it ended: killed or "
            "crashed); stimulation was stopped by the application at +3 ms",
        )
        with store.unit_of_work(actor) as repo:
            repo.add_trial(sid, record)
    with store.unit_of_work(actor) as repo:
        repo.end_session(sid, "aborted", "the real-time process stopped")
    store.close()
    return session.url


@pytest.fixture(autouse=True)
def logged_in(monkeypatch) -> None:
    monkeypatch.setenv("FESAPP_USER", THERAPIST)
    monkeypatch.setenv("FESAPP_PASSWORD", PASSWORD)


def test_by_sample_keeps_the_width_of_an_empty_signal() -> None:
    assert by_sample(np.zeros((0, 2))).shape == (0, 2)
    assert by_sample(np.zeros(0)).shape == (0, 1)
    assert by_sample(np.arange(3)).shape == (3, 1)
    assert by_sample(np.zeros((4, 2, 1))).shape == (4, 2)


def test_the_dose_counts_a_one_sample_trial_and_ignores_an_empty_one() -> None:
    config = {"task": {"Ts": 0.01}, "stimulation": {"frequency_hz": 25.0, "channel": 1}}
    dose = session_dose(config, [_short(0), _short(1)])
    assert dose.stimulated_repetitions == 1
    assert dose.stimulated_time_s == pytest.approx(0.01)
    assert dose.channels[0].charge_uc == pytest.approx(120 * 20 * 25 * 0.01 / 1000)
    assert session_dose(config, [_short(0)]).channels == ()


@pytest.mark.parametrize("fmt", ["json", "csv", "html", "pdf"])
def test_every_export_of_a_session_with_short_trials(url, tmp_path, capsys, fmt) -> None:
    argv = ["export", "2", "--format", fmt, "--out", str(tmp_path), "--db", url]
    assert fesapp.cli.main(argv) == 0
    assert capsys.readouterr().out.strip()


@pytest.mark.parametrize("fmt", ["json", "csv", "html", "pdf"])
def test_the_progress_report_with_short_trials(url, tmp_path, capsys, fmt) -> None:
    argv = ["report", "patient", CODE, "--format", fmt, "--out", str(tmp_path), "--db", url]
    assert fesapp.cli.main(argv) == 0, capsys.readouterr().err


@pytest.mark.parametrize("n", [0, 1])
def test_trial_panels_draw_a_trial_cut_short(n) -> None:
    """The trial panels of the html/pdf export (seen failing on a 0-sample trial of a
    real-time session, test_rt_stop_path)."""
    from fesapp.figures import trial_panels_figure

    s = _short(n)
    panel = {"label": "trial 1", "time": s["time_s"], "angle": s["angle"],
             "reference": s["reference"], "voluntary": s["voluntary_effort"],
             "pulse_width_us": s["pulse_width_us"], "note": "aborted"}  # fmt: skip
    assert trial_panels_figure([panel]) is not None
