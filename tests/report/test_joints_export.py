"""Exports of multi-joint sessions (issue 25): per joint in every format, from a 3-joint
session with an aborted trial and a trial with missed samples; and the progress report per
joint. Single-joint exports are pinned by the golden files of test_export and test_progress."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from fesapp.report import export_patient, export_session, load_report
from fesapp.report.plots import all_joint_figure_specs, figure_specs
from fesapp.units import rms_deg
from tests.report.conftest import EPOCH
from tests.report.joint_builders import ABORT, CODE, MISSING, JointFixture, N, build_joints
from tests.report.pdftext import pdf_text

TITLES = (
    "Shoulder flexion (anterior deltoid, channel 1)",
    "Elbow extension (triceps, channel 2)",
    "Wrist extension (wrist extensors, channel 3)",
)


@pytest.fixture(scope="module")
def arm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[JointFixture]:
    fixture = build_joints(tmp_path_factory.mktemp("joints") / "store.db")
    yield fixture
    fixture.store.close()


@pytest.fixture(scope="module")
def files(arm, tmp_path_factory) -> dict[str, bytes]:
    """Session 1 in every format and the patient's progress, SOURCE_DATE_EPOCH fixed."""
    out = tmp_path_factory.mktemp("out")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        paths: list[Path] = []
        for fmt in ("json", "csv", "html", "pdf"):
            paths += export_session(arm.store, arm.actor, arm.session_ids[0], fmt, out)
            paths += export_patient(arm.store, arm.actor, CODE, fmt, out)
    return {p.name: p.read_bytes() for p in paths}


def _rows(data: bytes) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(data.decode())))


def test_file_names_add_the_joint_tables(files) -> None:
    assert sorted(files) == [
        "patient-P-077-joints.csv",
        "patient-P-077-progress.csv",
        "patient-P-077-progress.html",
        "patient-P-077-progress.json",
        "patient-P-077-progress.pdf",
        "patient-P-077-ratings.csv",
        "session-1-events.csv",
        "session-1-joints.csv",
        "session-1-record.csv",
        "session-1-signals.csv",
        "session-1-trials.csv",
        "session-1.html",
        "session-1.json",
        "session-1.pdf",
    ]


def test_json_has_each_joint_of_each_trial(files) -> None:
    doc = json.loads(files["session-1.json"])
    assert [j["title"] for j in doc["joints"]] == list(TITLES)
    assert [j["candidates"] for j in doc["joints"]] == [[0, 1], [2, 3], [4, 5]]
    assert [len(t["joints"]) for t in doc["trials"]] == [3, 3, 3, 3]
    shoulder, elbow, wrist = doc["trials"][1]["joints"]
    assert (shoulder["joint"], shoulder["channel"], shoulder["muscle"]) == (
        "shoulder", 1, "anterior deltoid",
    )  # fmt: skip
    assert shoulder["selected_model"] == "fitted model" and shoulder["selected"]["T"] == 32
    assert shoulder["bank_candidate"]["index"] == 1
    assert elbow["selected_model"] == "bank candidate" and elbow["selected_candidate"] == 3
    assert (wrist["k_shown"], wrist["k_se"], wrist["k_uncertain"]) == (0.75, 0.0625, False)
    assert wrist["error_reference"] == 0.125
    assert wrist["rms_error_reference_deg"] == pytest.approx(rms_deg(0.125, N))
    assert wrist["signals"]["angle"]["shape"] == [N]
    assert wrist["signals"]["pulse_width_us"]["dtype"] == "<i2"


def test_the_dose_is_per_joint_channel(files) -> None:
    doc = json.loads(files["session-1.json"])
    assert [c["channel"] for c in doc["dose"]["channels"]] == [1, 2, 3]
    assert "channel[3].delivered_charge" in files["session-1-record.csv"].decode()


def test_json_aborted_and_missing_samples_per_joint(files) -> None:
    doc = json.loads(files["session-1.json"])
    aborted = doc["trials"][2]
    assert (aborted["status"], aborted["abort_reason"]) == ("aborted", ABORT)
    for joint in aborted["joints"]:
        assert joint["error_reference"] is None and joint["rms_error_reference_deg"] is None
        assert sorted(joint["signals"]) == ["angle", "current_ma", "pulse_width_us", "time_s"]
        assert joint["signals"]["angle"]["shape"] == [20]
    stalled = doc["trials"][3]
    assert stalled["missing_samples"] == len(MISSING)
    for joint in stalled["joints"]:
        values = joint["signals"]["angle"]["values"]
        assert [values[i] for i in MISSING] == [None] * len(MISSING)
        assert values[MISSING.stop] is not None and values[MISSING.start - 1] is not None


def test_csv_one_row_per_trial_and_joint_in_degrees(files) -> None:
    rows = _rows(files["session-1-joints.csv"])
    assert [(r["trial_index"], r["joint"]) for r in rows] == [
        (str(t), j) for t in range(4) for j in ("shoulder", "elbow", "wrist")
    ]
    first = rows[3]  # trial 1, shoulder
    assert float(first["rms_error_reference_deg"]) == pytest.approx(rms_deg(0.5, N))
    assert first["error_reference_norm_rad"] == "0.5"
    assert (first["fitted_model_T_samples"], first["fitted_model_T_s"]) == ("32", "0.32")
    assert (first["k_shown"], first["k_uncertain"], first["channel"]) == ("0.5", "0", "1")
    assert rows[6]["status"] == "aborted" and rows[6]["rms_error_reference_deg"] == ""
    signals = files["session-1-signals.csv"].decode().splitlines()
    assert "angle_deg[shoulder],angle_deg[elbow],angle_deg[wrist]" in signals[0]
    stalled = [r for r in _rows(files["session-1-signals.csv"]) if r["trial_index"] == "3"]
    assert [stalled[i]["angle_deg[elbow]"] for i in MISSING] == [""] * len(MISSING)


def test_html_per_joint_headings_tables_and_figures(arm, files) -> None:
    html = files["session-1.html"].decode()
    for n, title in enumerate(TITLES):
        assert f"<h2>{title}</h2>" in html
        section = html[html.index(f'<section id="joint-{n}">') :]
        section = section[: section.index("</section>")]
        assert "patient&#x27;s own effort k" in section and "RMS error vs reference [°]" in section
        assert f'id="fig-joint-{n}-last"' in section and f'id="fig-joint-{n}-error"' in section
    assert "The elbow angle measured by the imu: after each trial" in html
    report = load_report(arm.store, arm.actor, arm.session_ids[0])
    images = re.findall(r'src="data:image/png;base64,', html)
    # the session's figures (no model-per-trial figure: the models are the joints') and the
    # joints': voluntary, trials-1, error, stimulation and two per joint
    assert len(images) == len(figure_specs(report)) + len(all_joint_figure_specs(report)) == 10
    assert 'id="fig-switching"' not in html
    assert "elbow angle, selected reference" not in html  # the trials' figure names no joint
    wrist = html[html.index('<section id="joint-2">') :]
    cells = re.findall(r"<td>([^<]*)</td>", wrist[: wrist.index("</table>")])
    assert cells[:8] == ["0 (voluntary)", "complete", f"{rms_deg(0.25, N):.1f}", "-",
                         "0.75 uncertain", "-", "-", "0"]  # fmt: skip


def test_pdf_has_the_joint_tables(files) -> None:
    text = pdf_text(files["session-1.pdf"]).replace("\x01", "fl").replace("\x05", "fl")  # ligatures
    for title in TITLES:
        assert title in text


def test_progress_per_joint(files) -> None:
    doc = json.loads(files["patient-P-077-progress.json"])
    first, second = doc["sessions"]
    assert [j["title"] for j in first["joints"]] == list(TITLES)
    # session 1's final trial has NaN (missed) angles: its error is over the samples it has
    shoulder = first["joints"][0]
    assert shoulder["final_error_deg"] is not None and math.isfinite(shoulder["final_error_deg"])
    assert second["joints"][0]["final_error_deg"] < shoulder["final_error_deg"]
    assert [j["k"] for j in second["joints"]] == [0.4375, 0.5625, 0.6875]
    rows = _rows(files["patient-P-077-joints.csv"])
    assert [(r["session_id"], r["joint"]) for r in rows] == [
        (s, j) for s in ("1", "2") for j in ("shoulder", "elbow", "wrist")
    ]
    html = files["patient-P-077-progress.html"].decode()
    assert "<h2>Per joint</h2>" in html and 'alt="progress per joint"' in html
    assert TITLES[2] in html
    assert "Wrist extension (wrist extensors, channel 3): voluntary-only error" in pdf_text(
        files["patient-P-077-progress.pdf"]
    )


def test_exports_are_byte_stable_and_steps_counted(arm, files, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    calls: list[tuple[int, int]] = []
    for fmt in ("json", "csv"):
        for p in export_session(
            arm.store, arm.actor, arm.session_ids[0], fmt, tmp_path,
            lambda done, total, what: calls.append((done, total)),
        ):  # fmt: skip
            assert p.read_bytes() == files[p.name], p.name
    assert calls[-1] == (5, 5)  # csv: the joints file is a step of its own
    calls.clear()
    export_patient(
        arm.store, arm.actor, CODE, "csv", tmp_path, lambda d, t, w: calls.append((d, t))
    )
    assert calls[-1] == (3, 3)


# --- the session-wide tables of a multi-joint session: per joint, never a bare "-" ----------
def _html_table(html: str, title: str) -> list[list[str]]:
    """The body cells of the HTML table under <h2>title</h2>."""
    part = html[html.index(f"<h2>{title}</h2>") :]
    body = part[part.index("<tbody>") : part.index("</tbody>")]
    return [re.findall(r"<td>([^<]*)</td>", row) for row in re.findall(r"<tr.*?</tr>", body)]


def _deg(norm: float) -> str:
    return f"{rms_deg(norm, N):.1f}"


def test_html_trials_table_reads_each_joint(files) -> None:
    """A multi-joint trial: its worst joint's RMS error, named; where each joint has its own
    k, stimulation effect and model, a pointer to the joint tables (a '-' only where no joint
    has one, as for a single-joint trial)."""
    html = files["session-1.html"].decode()
    rows = {r[0]: r for r in _html_table(html, "Trials")}
    # columns: trial, status, why, movement, new model, k, assistance, effect, ref, intent, ...
    voluntary, first, aborted, stalled = rows["0 (voluntary)"], rows["1"], rows["2"], rows["3"]
    assert (first[3], first[5], first[7]) == ("per joint, below",) * 3
    assert first[8] == f"{_deg(1 / 2)} (shoulder)"  # the shoulder's error is the largest
    assert stalled[8] == f"{_deg(1 / 4)} (shoulder)"
    assert first[9] == "-"  # no joint has an error against the intended movement stored
    assert voluntary[3] == "-" and voluntary[5] == "per joint, below" and voluntary[7] == "-"
    assert aborted[1] == "aborted" and aborted[8] == "-"  # aborted trials have no error
    assert "RMS errors here are those of its joint with the largest error (named)" in html


def test_html_summary_reads_each_joint(files) -> None:
    html = files["session-1.html"].decode()
    summary = dict(_html_table(html, "Summary"))  # type: ignore[arg-type]
    assert summary["final RMS errors"] == (
        f"trial 3: vs reference shoulder {_deg(1 / 4)}° · elbow {_deg(1 / 8)}° · wrist "
        f"{_deg(1 / 16)}°; vs intended movement shoulder - · elbow - · wrist -"
    )
    assert summary["patient&#x27;s own effort k"] == (
        "after trial 3: shoulder 0.50 ± 0.06 · elbow 0.62 ± 0.06 · wrist 0.75 ± 0.06"
    )
    # the last model of every joint is a bank candidate (the shoulder's fit was in trial 1)
    assert summary["selected model"] == " · ".join(
        f"{j}: movement duration 0.35 s" for j in ("shoulder", "elbow", "wrist")
    )


def test_html_controller_table_has_a_row_per_trial_and_joint(files) -> None:
    html = files["session-1.html"].decode()
    rows = _html_table(html, "Controller&#x27;s model per trial and joint (for engineers)")
    assert [(r[0], r[1]) for r in rows] == [
        (str(t), j) for t in range(4) for j in ("shoulder", "elbow", "wrist")
    ]
    assert rows[0][2:] == ["-"] * 8  # trial 0: no joint's model yet
    assert rows[3] == ["1", "shoulder", "fitted model", "0.75", "6", "0.5", "0.0625", "0.32",
                       "30", "1"]  # fmt: skip
    assert rows[4] == ["1", "elbow", "bank candidate", "1", "8", "0.5", "-", "0.35", "-", "3"]


def test_json_summary_has_each_joint(files) -> None:
    doc = json.loads(files["session-1.json"])
    shoulder, elbow, wrist = doc["summary"]["joints"]
    assert [j["joint"] for j in (shoulder, elbow, wrist)] == ["shoulder", "elbow", "wrist"]
    assert wrist["final_rms_reference_deg"] == pytest.approx(rms_deg(1 / 16, N))
    assert wrist["final_rms_intent_deg"] is None and wrist["final_trial"] == 3
    assert (elbow["selected_model"], elbow["selected_after_trial"]) == ("bank candidate", 3)
    assert elbow["selected"]["index"] == 3 and elbow["selected"]["T"] == 35
    assert (wrist["k_shown"], wrist["k_se"], wrist["k_uncertain"], wrist["k_after_trial"]) == (
        0.75, 0.0625, False, 3,
    )  # fmt: skip
    assert doc["notes"]["patient_effort"].startswith("after trial 3: shoulder 0.50 ± 0.06 · ")


def test_pdf_summary_and_tables_read_each_joint(files) -> None:
    text = pdf_text(files["session-1.pdf"])
    assert "after trial 3: shoulder 0.50 ± 0.06 · elbow 0.62 ± 0.06 · wrist 0.75 ± 0.06" in text
    assert "Controller's model per trial and joint (for engineers)" in text
    assert f"{_deg(1 / 2)} (shoulder)" in text
    assert "not estimated" not in text  # the k is each joint's, not missing


def test_a_joint_ramp_event_names_its_joint() -> None:
    from fesapp.wording import event_sentence

    ramp = {"motor_threshold_us": 66, "target_us": 194, "threshold_us": 60.0, "gain_us": 80.0}
    detail = {"detail": "stimulation calibration", "status": "complete", "ramp": ramp}
    assert event_sentence("note", detail).startswith(
        "Stimulation calibration ramp: the joint first moved at 66 us"
    )  # a single-joint session's, as before
    assert event_sentence("note", detail | {"joint": "elbow"}).startswith(
        "Stimulation calibration ramp of the elbow: the joint first moved at 66 us"
    )
    assert event_sentence("note", detail | {"joint": "wrist", "status": "aborted"}) == (
        "Stimulation calibration ramp of the wrist stopped early (aborted)."
    )
