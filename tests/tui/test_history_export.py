"""Pilot tests of the history screen and exporting a session from it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from fesapp.session.setup import SessionConfig, build_session
from fesapp.tui.screens.history import HistoryScreen
from tests.tui.conftest import login, sync, until

SIZE = (120, 45)


def reports_in_this_tree() -> bool:
    """fesapp.report present in the fesapp package under test (not found elsewhere on the path)."""
    import fesapp

    spec = importlib.util.find_spec("fesapp.report")
    here = Path(fesapp.__file__).parent
    return spec is not None and spec.origin is not None and Path(spec.origin).is_relative_to(here)


REPORTS = reports_in_this_tree()


def recorded_session(seeded, trials: int = 1) -> int:
    """A finished mock session of DEMO-001 (calibration + `trials`), in simulated time."""
    runner = build_session(seeded.store, seeded.admin, seeded.patient_id, SessionConfig())
    try:
        runner.calibrate()
        runner.confirm_map("test")
        for _ in range(trials):
            runner.run_trial()
        runner.end("completed")
    finally:
        runner.close()
    return runner.recorder.session_id


async def open_history(pilot) -> None:
    await login(pilot)
    await pilot.press("enter")  # DEMO-001
    await pilot.pause()
    await pilot.press("h")
    await pilot.pause()


@sync
async def test_history_lists_sessions_with_their_trials_and_error_curve(make_app, seeded):
    session_id = recorded_session(seeded, trials=2)
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        screen = app.screen
        assert isinstance(screen, HistoryScreen)
        assert screen.query_one("#sessions").row_count == 1
        assert screen.session_id == session_id
        trials = screen.query_one("#trials")
        assert trials.row_count == 3
        assert [trials.get_row_at(i)[1] for i in range(3)] == ["complete"] * 3
        chart = str(screen.query_one("#errors").render())
        assert chart.splitlines()[-1].split() == ["trial", "0", "1", "2"]  # trial numbers
        assert "┤" in chart and "°" in str(screen.query_one("#chart-label").render())
        # the configured map is the virtual muscle's own: the fitted stimulation effect is 100 %
        title = str(screen.query_one("#trials-title").render())
        assert "stimulation effect 100 % (trial 1) -> 100 % (trial 2)" in title, title
        row = trials.get_row_at(2)
        assert row[2] == "4.0"  # length in seconds
        assert 0 < float(row[3]) < 90  # RMS error in degrees, not a 2-norm in radians
        # the selected model as its movement duration in seconds (its k is not the patient's)
        assert 0 < float(row[6].split()[0]) < 10 and "k" not in row[6]


@sync
async def test_history_shows_an_aborted_trial_in_place(make_app, seeded):
    from fesapp.session.faults import FaultPlan, FaultSpec

    runner = build_session(seeded.store, seeded.admin, seeded.patient_id, SessionConfig())
    try:
        runner.calibrate()
        runner.confirm_map("test")
        runner.fault_plan = FaultPlan([FaultSpec("sensor-dropout", 1, 1.0)], 0.01)
        runner.run_trial()
        runner.rearm()
        runner.run_trial()
        runner.end("completed")
    finally:
        runner.close()
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        lines = str(app.screen.query_one("#errors").render()).splitlines()
        assert lines[-1].split() == ["trial", "0", "1", "2"]
        bottom = lines[-3]  # the lowest row of bars: trial 1 is marked aborted in its column
        columns = bottom[bottom.index("┤") + 1 :]
        assert columns[4:8].strip() == "✗" and "✗" not in columns[:4] + columns[8:]
        note = app.screen.query_one("#trials").get_row_at(1)[-1]
        assert "sensor stopped sending" in note


@pytest.mark.skipif(not REPORTS, reason="reports not merged yet (fesapp.report is missing)")
@sync
async def test_export_from_history(make_app, seeded):
    session_id = recorded_session(seeded)
    app = make_app()
    out = seeded.path / "exports"
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        await pilot.press("x")
        await pilot.pause()
        await pilot.press("ctrl+s")  # the default formats: HTML, CSV, JSON
        await app.workers.wait_for_complete()
        message = app.screen.query_one("#export-message")
        await until(
            pilot, lambda: "Wrote" in str(message.render()), what=f"export: {message.render()}"
        )
    names = sorted(p.name for p in out.iterdir())
    assert f"session-{session_id}.html" in names
    assert f"session-{session_id}.json" in names
    assert any(n.endswith(".csv") for n in names)
