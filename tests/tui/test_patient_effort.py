"""The patient's own effort k reaches the therapist: stored per trial by the session, shown in
the live view and in the history, and check trials announced before they run."""

from __future__ import annotations

import dataclasses

from fesapp.session.state import State
from fesapp.session.trial.record import effort_fields
from fesapp.store.sessions import TrialRecord
from fesapp.tui.screens.history import HistoryScreen
from fesapp.tui.screens.live_text import next_trial_text
from tests.tui.conftest import sync, until
from tests.tui.test_history_export import open_history, recorded_session
from tests.tui.test_session_flows import calibrate, open_live_session

SIZE = (120, 45)
CHECK_SENTENCE = (
    "Next trial is a check trial: assistance is reduced to 70 % so the patient's own effort "
    "can be measured."
)


def test_a_clinical_session_stores_the_k_it_showed_after_every_trial(seeded) -> None:
    session_id = recorded_session(seeded, trials=3)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        trials = repo.list_trials(session_id)
        assert [t.trial_index for t in trials] == [0, 1, 2, 3]
        for t in trials:  # clinical mode (the form's default): a k after every complete trial
            assert t.k_shown is not None and 0 <= t.k_shown <= 2, t.trial_index
            assert t.k_uncertain is not None and (t.k_uncertain or t.k_se is not None)
            # the trial it was measured on is one the therapist saw, no later than this one
            assert t.k_measured_trial is None or 0 <= t.k_measured_trial <= t.trial_index
        assert (trials[0].assistance, trials[0].check_trial) == (None, None)  # voluntary
        assert [(t.assistance, t.check_trial) for t in trials[1:]] == [(1.0, False)] * 3


def test_an_aborted_check_trial_keeps_the_assistance_it_was_planned_with(seeded) -> None:
    """An aborted trial has no learning step of its own: its assistance is the one the step
    before planned. The engine numbers complete trials from 1; the store names session trials."""
    from fesapp.session.setup import SessionConfig, build_session

    runner = build_session(seeded.store, seeded.admin, seeded.patient_id, SessionConfig())
    try:
        runner.calibrate()
        runner.confirm_map("test")
        runner.run_trial()
        last = runner.last_update
        assert last is not None and last.trial == 2  # engine trial 2 = session trial 1
        assert runner.engine_trials == {1: 0, 2: 1}
    finally:
        runner.end("completed")
        runner.close()
    planned = dataclasses.replace(
        last, clinical=dataclasses.replace(last.clinical, next_check=True, next_assistance=0.7)
    )
    assert effort_fields(None, planned, False, runner.engine_trials) == {
        "check_trial": True,
        "assistance": 0.7,
        "k_shown": None,
        "k_se": None,
        "k_uncertain": None,
        "k_measured_trial": None,
        "stim_effect": None,  # an aborted trial has no fit of its own
    }
    measured = dataclasses.replace(last, clinical=dataclasses.replace(
        last.clinical, k_shown=0.3, k_se=0.01, k_uncertain=False, k_measured_trial=2,
        was_check=True, assistance=0.7,
    ))  # fmt: skip
    fields = effort_fields(measured, None, False, runner.engine_trials)
    assert fields["k_measured_trial"] == 1 and fields["check_trial"] is True
    assert set(fields) <= {f.name for f in dataclasses.fields(TrialRecord)}


@sync
async def test_the_live_view_shows_the_patients_k_and_announces_a_check_trial(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        await calibrate(pilot, runner)
        await pilot.press("t")
        await until(pilot, lambda: len(runner.trials) == 2 and runner.state is State.READY,
                    what="trial 1 done")  # fmt: skip
        screen = app.screen
        last = runner.trials[-1]
        text = str(screen.query_one("#effort").render())
        assert "Patient's own effort k" in text
        u = last.update.clinical
        if u.k_uncertain and u.k_measured_trial is not None:
            assert "uncertain: last measured on trial " in text
        elif u.k_uncertain:
            assert "uncertain: the data do not determine it yet" in text
        else:
            assert f"{u.k_shown:.2f} ± " in text and "(measured on trial " in text
        k_column = screen.query_one("#trials").get_row_at(1)[5]
        assert k_column.startswith(f"{u.k_shown:.2f}")
        assert CHECK_SENTENCE not in screen.query_one("#banner").detail
        # The control core plans a check trial (its fields on TrialUpdate.clinical): the banner
        # says so.
        runner.last_update = dataclasses.replace(
            last.update, clinical=dataclasses.replace(u, next_check=True, next_assistance=0.7)
        )
        screen.poll()
        await pilot.pause()
        assert screen.query_one("#banner").detail == f"next: trial 2. {CHECK_SENTENCE}"


def test_next_trial_text_names_only_what_will_happen() -> None:
    assert next_trial_text(3, None) == "next: trial 3"


@sync
async def test_history_shows_the_k_per_trial_and_the_sessions_k_in_a_sentence(make_app, seeded):
    session_id = recorded_session(seeded, trials=2)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        last = repo.list_trials(session_id)[-1]
        k, uncertain, on = last.k_shown, last.k_uncertain, last.k_measured_trial
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        screen = app.screen
        assert isinstance(screen, HistoryScreen)
        title = str(screen.query_one("#trials-title").render())
        if uncertain:
            assert f"Patient's own effort k {k:.2f} — uncertain" in title
        else:
            assert f"Patient's own effort k {k:.2f} ± " in title
            assert on is None or f"(measured on trial {on})" in title
        trials = screen.query_one("#trials")
        assert [str(trials.get_row_at(i)[5]).split()[0] for i in range(3)] != ["", "", ""]
        assert str(trials.get_row_at(2)[5]).startswith(f"{k:.2f}")


def test_a_tiny_standard_error_is_not_shown_as_zero() -> None:
    from fesapp.effort_wording import k_cell, k_sentence

    assert (
        k_sentence(0.5, 0.001, False, 4)
        == "Patient's own effort k 0.50 ± <0.01 (measured on trial 4)"
    )
    assert k_cell(0.3, 0.012, False) == "0.30 ± 0.01"
    assert k_cell(1.15, 0.2, True) == "1.15 uncertain"
