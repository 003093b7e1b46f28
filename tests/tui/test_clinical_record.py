"""Pilot tests of the clinical record in the TUI: the comfort rating after a trial and its limit,
the session-chart forms at start and end, the Progress screen and its export, archiving."""

from __future__ import annotations

import json

from fesapp.session.state import State
from fesapp.tui.screens.archive import ArchivedPatientsScreen
from fesapp.tui.screens.chart import SessionChartScreen, chart_values
from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.screens.history import HistoryScreen
from fesapp.tui.screens.live import LiveSessionScreen
from fesapp.tui.screens.patients import PatientsScreen
from fesapp.tui.screens.progress import ProgressExportScreen, ProgressScreen
from fesapp.tui.screens.rating import RatingBar
from tests.tui.conftest import login, sync, until
from tests.tui.test_history_export import recorded_session
from tests.tui.test_session_flows import calibrate, open_live_session

SIZE = (120, 45)


async def one_trial(pilot, runner, n: int) -> None:
    await pilot.press("t")
    await until(pilot, lambda: runner.state is State.READY and len(runner.trials) == n)
    await pilot.pause()


def ratings_and_events(seeded, session_id: int):
    with seeded.store.unit_of_work(seeded.admin) as repo:
        ratings = [(r.trial_index, r.rating, r.note) for r in repo.list_ratings(session_id)]
        events = [(e.kind, e.trial_index, dict(e.detail)) for e in repo.list_events(session_id)]
        audit = {
            a.field: json.loads(a.new_value)
            for a in repo.audit_entries("trial_rating")
            if a.new_value is not None
        }
    return ratings, [e for e in events if e[0] in ("warning", "note") and "what" in e[2]], audit


@sync
async def test_rating_with_one_key_a_note_and_skipping(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        session_id = runner.recorder.session_id
        await calibrate(pilot, runner)
        bar = app.screen.query_one(RatingBar)
        assert not bar.display  # the voluntary-only trial is not rated
        await one_trial(pilot, runner, 2)
        assert bar.display and bar.waiting and app.focused is bar
        await pilot.press("n", *"tingling, fades", "enter")  # Space types: nothing stimulates
        assert runner.state is State.READY
        await pilot.press("3")
        await pilot.pause()
        assert not bar.waiting and "comfort 3" in str(bar.query_one("#rating-question").render())
        await one_trial(pilot, runner, 3)
        await pilot.press("plus")  # 10 with one key: at the default limit 7, asks
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("y")
        await pilot.pause()
        assert isinstance(app.screen, LiveSessionScreen)
        await one_trial(pilot, runner, 4)
        await one_trial(pilot, runner, 5)  # trial 3 skipped by going on with T
        await pilot.press("s")  # trial 4 skipped with S
        await pilot.pause()
        assert not bar.display and runner.state is State.READY
    ratings, events, audit = ratings_and_events(seeded, session_id)
    assert ratings == [(1, 3, "tingling, fades"), (2, 10, None)]
    assert [(k, t, d.get("decision"), d.get("rating")) for k, t, d in events] == [
        ("warning", 2, None, 10),
        ("note", 2, "continue", None),
    ]
    assert audit["rating"] == 10 and audit["note"] == "tingling, fades"


@sync
async def test_no_at_the_comfort_limit_ends_the_session(make_app, seeded):
    with seeded.store.unit_of_work(seeded.admin) as repo:
        repo.set_comfort_limit(seeded.patient_id, 4)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        session_id = runner.recorder.session_id
        await calibrate(pilot, runner)
        await one_trial(pilot, runner, 2)
        await pilot.press("3")  # below the limit: no question
        await pilot.pause()
        assert isinstance(app.screen, LiveSessionScreen)
        await one_trial(pilot, runner, 3)
        await pilot.press("4")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        assert "limit (4)" in str(app.screen.query_one("#confirm-question").render())
        await pilot.press("n")
        await until(pilot, lambda: app.runner is None, what="session end")
        assert isinstance(app.screen, HistoryScreen)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert repo.get_session(session_id).status == "completed"
    ratings, events, _ = ratings_and_events(seeded, session_id)
    assert ratings == [(1, 3, None), (2, 4, None)]
    assert [(k, d.get("decision")) for k, _, d in events] == [
        ("warning", None),
        ("note", "end session"),
    ]


@sync
async def test_chart_forms_at_session_start_and_end(make_app, seeded, monkeypatch):
    monkeypatch.setattr(LiveSessionScreen, "ASK_CHART", True)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "s")
        await pilot.pause()
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, SessionChartScreen), what="start form")
        form = app.screen
        session_id = app.runner.recorder.session_id
        assert form.query_one("#chart-muscle").value == "triceps brachii"
        assert form.query_one("#chart-channel").value == "1"
        form.query_one("#chart-channel").value = "9"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "channel must be 1-8" in str(form.query_one("#chart-message").render())
        form.query_one("#chart-channel").value = "1"
        form.query_one("#chart-side").value = "left"
        form.query_one("#chart-electrode_size").value = "5x5 cm"
        form.query_one("#chart-position_pick").value = "motor point of the long head"
        form.query_one("#chart-skin_before").value = "intact"
        await pilot.click("#chart-skin_before_note")
        await pilot.press(*"no marks")  # typed: Space types in the form before any trial
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, LiveSessionScreen)
        runner = app.runner
        await calibrate(pilot, runner)
        await pilot.press("e", "y")
        await until(pilot, lambda: isinstance(app.screen, SessionChartScreen), what="end form")
        end = app.screen
        dose = str(end.query_one("#chart-dose").render())
        assert dose.startswith("Dose: ") and "0 repetitions" in dose  # calibration only
        end.query_one("#chart-skin_after").value = "redness"
        end.query_one("#chart-notes").value = "good effort; rests needed"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, HistoryScreen)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        row = repo.get_session_record(session_id)
        audit = {
            a.field: (a.actor, json.loads(a.new_value))
            for a in repo.audit_entries("session_record", session_id)
        }
    assert (row.side, row.positions, row.skin_before_note) == (
        "left",
        "motor point of the long head",
        "no marks",
    )
    assert (row.skin_after, row.notes) == ("redness", "good effort; rests needed")
    assert audit == {
        "channel": ("demo", 1),
        "muscle": ("demo", "triceps brachii"),
        "side": ("demo", "left"),
        "electrode_size": ("demo", "5x5 cm"),
        "positions": ("demo", "motor point of the long head"),
        "skin_before": ("demo", "intact"),
        "skin_before_note": ("demo", "no marks"),
        "skin_after": ("demo", "redness"),
        "notes": ("demo", "good effort; rests needed"),
    }


def test_chart_values_parse_the_form_text():
    assert chart_values({"channel": " 2 ", "muscle": "", "notes": " x "}) == {
        "channel": 2,
        "muscle": None,
        "notes": "x",
    }


@sync
async def test_progress_screen_and_its_audited_export(make_app, seeded):
    ids = [recorded_session(seeded, trials=1) for _ in range(2)]
    app = make_app()
    out = seeded.path / "exports"
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "g")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, ProgressScreen)
        table = screen.query_one("#progress")
        assert table.row_count == 2
        assert [table.get_row_at(i)[0] for i in range(2)] == [str(i) for i in ids]
        assert "RMS error" in str(screen.query_one("#p-error").render())
        await pilot.press("x")
        await pilot.pause()
        assert isinstance(app.screen, ProgressExportScreen)
        await pilot.press("ctrl+s")
        await app.workers.wait_for_complete()
        await pilot.pause()
    names = sorted(p.name for p in out.iterdir())
    assert "patient-DEMO-001-progress.json" in names and "patient-DEMO-001-progress.html" in names
    with seeded.store.unit_of_work(seeded.admin) as repo:
        rows = [(a.actor, a.field) for a in repo.audit_entries("export")]
    assert rows == [("demo", "patient_report")] * 3  # html, csv, json (pdf unticked)


@sync
async def test_archive_hides_the_patient_and_an_admin_restores_it(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "a")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("y")
        await pilot.pause()
        assert isinstance(app.screen, PatientsScreen)
        assert app.screen.query_one("#patients").row_count == 0
        await pilot.press("ctrl+r")
        await pilot.pause()
        assert isinstance(app.screen, ArchivedPatientsScreen)
        assert app.screen.query_one("#archived").row_count == 1
        await pilot.press("r")
        await pilot.pause()
        assert app.screen.query_one("#archived").row_count == 0
        await pilot.press("ctrl+b")
        await pilot.pause()
        assert app.screen.query_one("#patients").row_count == 1
    with seeded.store.unit_of_work(seeded.admin) as repo:
        fields = [a.field for a in repo.audit_entries("patient", seeded.patient_id)]
    assert fields.count("archived_at") == 2


@sync
async def test_comfort_limit_is_set_on_the_patient_page(make_app, seeded):
    from fesapp.tui.screens.rating import ComfortLimitScreen

    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "k")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, ComfortLimitScreen)
        assert screen.query_one("#comfort-limit").value == "7"
        screen.query_one("#comfort-limit").value = "11"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "0-10" in str(screen.query_one("#comfort-message").render())
        screen.query_one("#comfort-limit").value = "5"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert not isinstance(app.screen, ComfortLimitScreen)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert repo.get_patient(seeded.patient_id).comfort_limit == 5
        [row] = [a for a in repo.audit_entries("patient") if a.field == "comfort_limit"]
    assert (row.actor, row.old_value, row.new_value) == ("demo", "7", "5")


@sync
async def test_a_session_export_from_the_tui_is_audited(make_app, seeded):
    from tests.tui.test_history_export import open_history

    session_id = recorded_session(seeded)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        await pilot.press("x")
        await pilot.pause()
        await pilot.press("ctrl+s")
        await app.workers.wait_for_complete()
        await until(pilot, lambda: "Wrote" in str(app.screen.query_one("#export-message").render()))
    with seeded.store.unit_of_work(seeded.admin) as repo:
        rows = [(a.actor, a.entity_id, a.field) for a in repo.audit_entries("export")]
    assert rows == [("demo", session_id, "session_report")] * 3  # html, csv, json


@sync
async def test_a_put_off_chart_is_filled_in_later_from_the_history(make_app, seeded):
    from tests.tui.test_history_export import open_history

    session_id = recorded_session(seeded)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        await pilot.press("n")
        await pilot.pause()
        assert isinstance(app.screen, SessionChartScreen) and app.screen.part == "end"
        assert "Dose: " in str(app.screen.query_one("#chart-dose").render())
        app.screen.query_one("#chart-notes").value = "written the next morning"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, HistoryScreen)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert repo.get_session_record(session_id).notes == "written the next morning"
