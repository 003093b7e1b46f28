"""The report model: values taken from the stored session, summaries, identity never read."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import event

from fesapp.report import UnknownSession, load_report
from fesapp.report.build import stimulation_totals, summarize_value
from fesapp.report.model import INTENTION_NOTE
from tests.report.builders import ABORT_REASON, BANK, CODE, THERAPIST, signals


@pytest.fixture(scope="module")
def report(fixed):
    return load_report(fixed.store, fixed.actor, fixed.session_id)


def test_header_and_configuration(report, fixed) -> None:
    assert report.session_id == fixed.session_id
    assert report.patient_code == CODE
    assert report.therapist == THERAPIST
    assert report.status == "completed"
    assert report.limits.version == 1
    assert [c.channel for c in report.limits.channels] == [1, 2]
    assert report.config["Q"] == 10.0
    rows = dict(report.config_summary)
    assert rows["Q"] == "10" and rows["dwell"] == "1"
    assert rows["candidate bank"] == "4 candidates"
    assert rows["target angle"] == "85.9°"  # the stored 1.5 rad, as a therapist reads it
    assert rows["movement durations T"].endswith(" s")
    assert [(c.zeta, c.omega, c.k, c.T) for c in report.candidates] == BANK


def test_trials_carry_selected_model_and_abort(report) -> None:
    by_index = {t.index: t for t in report.trials}
    assert sorted(by_index) == [0, 1, 2, 3, 4, 5]
    assert by_index[0].voluntary and by_index[0].selected is None
    assert (by_index[2].selected.index, by_index[2].switched) == (3, True)
    assert (by_index[2].selected.omega, by_index[2].selected.T) == (8.0, 50)
    aborted = by_index[4]
    assert (aborted.status, aborted.abort_reason) == ("aborted", ABORT_REASON)
    assert aborted.n_samples == 25 and "applied_input" not in aborted.signals
    assert aborted.duration_s == pytest.approx(0.25)
    # trial 3: the clipping event, the comfort warning (rating 8 >= 7) and its decision
    assert by_index[3].n_events == 3 and by_index[4].n_events == 1
    assert by_index[1].residual is not None and by_index[1].residual.shape == (4,)


def test_stimulation_totals_match_the_stored_signals(report) -> None:
    trial = next(t for t in report.trials if t.index == 1)
    sig = signals(1, BANK[0][3], stimulate=True)
    pw, cur = sig["pulse_width_us"].astype(float), sig["current_ma"].astype(float)
    assert trial.stimulation.total_charge_nc == pytest.approx(float((pw * cur).sum()))
    assert trial.stimulation.max_pulse_width_us == int(sig["pulse_width_us"].max())
    assert trial.stimulation.max_current_ma == 20
    voluntary = report.trials[0].stimulation
    assert (voluntary.total_charge_nc, voluntary.stimulated_samples) == (0.0, 0)


def test_summary(report) -> None:
    s = report.summary
    assert (s.n_trials, s.n_complete, s.n_aborted) == (6, 5, 1)
    assert s.aborted == ((4, ABORT_REASON),)
    assert s.final_trial == 5
    assert s.final_error_reference == pytest.approx(0.5 / 6)
    assert s.final_error_intent == pytest.approx(0.625 / 6)
    assert s.selected is not None and s.selected.index == 3
    assert s.n_switches == 1
    assert dict(s.events_by_kind) == {"clipped": 1, "note": 2, "violation": 1, "warning": 1}
    charges = [t.stimulation.total_charge_nc for t in report.trials]
    assert s.stimulation.total_charge_nc == pytest.approx(sum(charges))
    assert s.stimulation.max_pulse_width_us == max(
        t.stimulation.max_pulse_width_us for t in report.trials
    )


def test_intention_is_not_invented(report) -> None:
    assert report.intention_recorded is False
    assert all("intention" not in t.signals for t in report.trials)
    assert "not stored" in INTENTION_NOTE


def test_loading_the_report_never_touches_identity(fixed) -> None:
    statements: list[str] = []

    def record(conn, cursor, statement, *args) -> None:
        statements.append(statement.lower())

    event.listen(fixed.store.engine, "before_cursor_execute", record)
    try:
        load_report(fixed.store, fixed.actor, fixed.session_id)
    finally:
        event.remove(fixed.store.engine, "before_cursor_execute", record)
    assert any("from sessions" in s for s in statements)
    assert not any("patient_identities" in s for s in statements)


def test_unknown_session(fixed) -> None:
    with pytest.raises(UnknownSession, match="session 999 does not exist"):
        load_report(fixed.store, fixed.actor, 999)
    with pytest.raises(UnknownSession, match="whole number"):
        load_report(fixed.store, fixed.actor, "1")  # type: ignore[arg-type]


def test_stimulation_totals_edge_cases() -> None:
    assert stimulation_totals(None, None).total_charge_nc is None
    empty = stimulation_totals(np.zeros((0, 2), np.int16), np.zeros((0, 2), np.uint8))
    assert (empty.total_charge_nc, empty.stimulated_samples) == (0.0, 0)
    # int16 * uint8 would overflow in integer arithmetic; totals are computed in float
    big = stimulation_totals(np.full((1000, 1), 500, np.int16), np.full((1000, 1), 130, np.uint8))
    assert big.total_charge_nc == 500 * 130 * 1000
    with pytest.raises(ValueError, match="differ in shape"):
        stimulation_totals(np.zeros((3, 2)), np.zeros((3, 1)))


def test_summarize_value() -> None:
    assert summarize_value([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]) == "8 values, 0.1..0.8"
    assert summarize_value({"b": 1, "a": [1, 2]}) == "a: [1, 2]; b: 1"


def test_tables_speak_degrees_seconds_and_sentences(report) -> None:
    from fesapp.report.tables import events_table, limits_table, summary_table, trials_table

    trials = trials_table(report)
    assert all(
        "[" in h
        for h in trials.header
        if h
        not in (
            "trial", "status", "why it stopped", "new model", "events",
            "patient's own effort k",  # dimensionless, like k
        )
    )  # fmt: skip
    row = dict(zip(trials.header, trials.rows[1], strict=True))
    # 2-norm 0.25 rad over 60 samples -> RMS 0.0323 rad = 1.85°
    assert row["RMS error vs reference [°]"] == "1.8"
    assert row["movement duration [s]"] == "0.4" and row["new model"] == "no"
    # 70.96 uC at one pulse per control sample; delivered: x 40 Hz x 0.01 s
    assert row["delivered charge [uC]"] == "28.38"
    assert row["comfort [0-10 NRS]"] == "2"
    summary = dict(summary_table(report).rows)
    assert summary["final RMS errors"].endswith("°") and "rad" not in summary["final RMS errors"]
    assert summary["selected model"] == "movement duration 0.5 s"  # trial 5's candidate
    assert "nC" not in summary["stimulation totals"]
    assert "°" in dict(limits_table(report).rows)["angle window"]
    descriptions = [r[-1] for r in events_table(report).rows]
    assert descriptions[-1] == "Patient tired after trial 5."
    assert not any(d.startswith("{") for d in descriptions)


def test_one_k_per_trial_the_patients_and_the_controllers_model_apart(report) -> None:
    """The trials table shows one k, the patient's own effort; the bank candidate's zeta,
    omega, k and T are in the controller's technical table, labelled as the controller's."""
    from fesapp.report.tables import all_tables, controller_table, trials_table

    trials = trials_table(report)
    assert [h for h in trials.header if "k" in h.split()] == ["patient's own effort k"]
    assert not {"zeta", "omega [rad/s]", "k", "T [s]"} & set(trials.header)
    table = controller_table(report)
    assert table in all_tables(report) and "not the patient's" in table.note
    rows = {row[0]: dict(zip(table.header, row, strict=True)) for row in table.rows}
    assert rows["0"]["bank candidate"] == "-"  # the voluntary trial selects no model
    # trial 2 switched to candidate 3 (omega 8 rad/s, T 50 samples of 10 ms)
    assert (rows["2"]["bank candidate"], rows["2"]["omega [rad/s]"]) == ("3", "8")
    assert (rows["2"]["T [s]"], rows["2"]["switched"]) == ("0.5", "yes")
    assert "model k (not the patient's)" in table.header


def test_figure_titles_are_clinical() -> None:
    from fesapp.report.plots import _trials_title

    assert _trials_title(9, 9) == "Trial 9" and _trials_title(1, 8) == "Trials 1 to 8"


def test_the_patients_own_effort_k_reads_as_a_therapist_reads_it(report) -> None:
    """Clinical mode stores the k shown after each trial (migration 0005): the trials table
    gives it with its standard error, or flags it uncertain; check trials say their assistance;
    the summary says the k at the end of the session in one sentence."""
    from fesapp.report.tables import summary_table, trials_table

    trials = trials_table(report)
    k = trials.header.index("patient's own effort k")
    assistance = trials.header.index("assistance [% of the learned input]")
    cells = [(row[k], row[assistance]) for row in trials.rows]
    assert cells == [
        ("1.12 uncertain", "-"),  # voluntary trial 0: no stimulation, k not determined yet
        ("0.50 ± 0.12", "100 %"),
        ("0.38 ± 0.06", "100 %"),
        ("0.25 ± 0.03", "100 %"),
        ("-", "check trial (assistance 75 %)"),  # aborted: no learning step, no k
        ("0.31 ± 0.02", "check trial (assistance 75 %)"),
    ]
    summary = dict(summary_table(report).rows)["patient's own effort k"]
    assert summary == (
        "after trial 5: Patient's own effort k 0.31 ± 0.02 (measured on trial 5); "
        "2 check trials with reduced assistance"
    )
    assert report.trials[0].effort.sentence == (
        "Patient's own effort k 1.12 — uncertain: the data do not determine it yet"
    )


def test_a_session_without_k_says_why_instead_of_a_number(report) -> None:
    import dataclasses

    from fesapp.report.effort import NO_EFFORT, NO_K

    old = dataclasses.replace(
        report, trials=tuple(dataclasses.replace(t, effort=NO_EFFORT) for t in report.trials)
    )
    assert old.effort_sentence == NO_K
