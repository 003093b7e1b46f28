"""The TUI's multi-joint session (issue 25): the new-session form's joints, the live screen
with every joint (angles, references, one pulse per channel), the per-joint ramps and the
trial table's per-joint RMS and k, readable at 120x40 (simulated clock; the real-terminal
walk covers the real clock)."""

from __future__ import annotations

import numpy as np
from textual.widgets import DataTable, Input, Static

from fesapp.session.state import State
from fesapp.tui.screens.live import LiveSessionScreen
from fesapp.tui.screens.new_session import NewSessionScreen
from fesapp.tui.widgets.plot import LinePlot
from tests.tui.conftest import login, sync, until

SIZE = (120, 40)


async def _open(pilot, joints: str):
    app = pilot.app
    await login(pilot)
    await pilot.press("enter")  # DEMO-001
    await pilot.pause()
    await pilot.press("s")
    await until(pilot, lambda: isinstance(app.screen, NewSessionScreen), what="form")
    app.screen.query_one("#f-joints", Input).value = joints
    await pilot.press("ctrl+s")
    # building a 3-joint session (demo store, bank, devices) took over 60 s on a loaded run
    await until(pilot, lambda: isinstance(app.screen, LiveSessionScreen), 180, what="live screen")
    await pilot.pause()
    return app.runner


@sync
async def test_a_three_joint_session_from_the_form_to_its_trials(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await _open(pilot, "shoulder,elbow,wrist")
        screen = app.screen
        assert [j.joint for j in runner.joints] == ["shoulder", "elbow", "wrist"]
        info = str(screen.query_one("#session-info", Static).render())
        assert "576 candidate models (3 joints)" in info and "wrist ch 3" in info
        angle_plot = screen.query_one("#angle-plot", LinePlot)
        assert angle_plot.labels == ("reference", "shoulder", "elbow", "wrist")
        await pilot.press("c")  # the voluntary trial, then each joint's ramp in turn
        await until(
            pilot,
            lambda: runner.state is State.READY and not screen.busy and screen.ramp_done,
            120,
            what="calibrated: voluntary trial and three ramps",
        )
        ramps = str(screen.query_one("#ramp", Static).render())
        for joint in ("shoulder", "elbow", "wrist"):
            assert f"{joint}: Stimulation ramp: joint moved at" in ramps, ramps
        await pilot.press("t")
        await until(pilot, lambda: runner.state is State.READY and len(runner.trials) == 2, 60)
        await pilot.pause(0.3)
        table = screen.query_one("#trials", DataTable)
        headers = [str(c.label) for c in table.columns.values()]
        assert headers[3:6] == ["Shoulder RMS [°], k", "Elbow RMS [°], k", "Wrist RMS [°], k"]
        row = [str(c) for c in table.get_row_at(1)]
        assert row[1] == "complete" and all(" k 0." in cell for cell in row[3:6]), row
        # every joint's angle and reference drawn, one pulse series per channel
        assert len(angle_plot.series) == 6
        assert len(screen.query_one("#stim-plot", LinePlot).series) == 3
        effort = str(screen.query_one("#effort", Static).render())
        assert effort.startswith("Patient's own effort k: shoulder 0.") and "wrist 0." in effort
        # at 120x40 the table keeps its header and at least the two rows
        assert table.size.height >= 3 and table.region.bottom <= SIZE[1]


@sync
async def test_an_unknown_joint_is_named_in_the_form(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter")
        await pilot.pause()
        await pilot.press("s")
        await until(pilot, lambda: isinstance(app.screen, NewSessionScreen), what="form")
        app.screen.query_one("#f-joints", Input).value = "shoulder,knee"
        await pilot.press("ctrl+s")
        await pilot.pause()
        message = str(app.screen.query_one("#session-message", Static).render())
        assert "Unknown joint 'knee'" in message
        assert isinstance(app.screen, NewSessionScreen)


@sync
async def test_the_history_shows_each_joint_of_a_stored_session(make_app, seeded):
    from fesapp.session.setup import SessionConfig, build_session
    from fesapp.tui.screens.history import HistoryScreen
    from tests.tui.test_history_export import open_history

    config = SessionConfig(joints=("elbow", "wrist"))
    runner = build_session(seeded.store, seeded.admin, seeded.patient_id, config)
    try:
        runner.calibrate()
        runner.confirm_map("test")
        summary = runner.run_trial()
        runner.end("completed")
    finally:
        runner.close()
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        screen = app.screen
        assert isinstance(screen, HistoryScreen)
        table = screen.query_one("#trials", DataTable)
        headers = [str(c.label) for c in table.columns.values()]
        assert headers[3:5] == ["Elbow RMS [°], k", "Wrist RMS [°], k"]
        row = [str(c) for c in table.get_row_at(1)]
        k = f"{summary.joints[1].k_shown:.2f}"
        assert row[1] == "complete" and f"k {k}" in row[4], row
        # the session line has each joint's k; the chart its worst joint's error
        title = str(screen.query_one("#trials-title", Static).render())
        assert "Patient's own effort k after trial 1: elbow 0." in title and " · wrist " in title
        label = str(screen.query_one("#chart-label", Static).render())
        assert "of the joint with the largest" in label, label
        # the last trial's plots: each joint's reference and angle, each channel's pulse width
        angle = screen.query_one("#h-angle", LinePlot)
        pulse = screen.query_one("#h-pulse", LinePlot)
        assert angle.labels == ("reference", "elbow", "wrist")
        assert pulse.labels == ("elbow", "wrist")
        assert len(angle.series) == 4 and len(pulse.series) == 2
        stored = screen.figures.signals[1]
        for j in range(2):  # degrees of each joint's own column, not the first joint's twice
            assert np.allclose(angle.series[2 + j], np.degrees(stored["angle"][:, j]))
            assert np.allclose(pulse.series[j], stored["pulse_width_us"][:, j])
        assert not np.allclose(angle.series[2], angle.series[3])
        rendered = str(angle.render())
        assert "elbow" in rendered and "wrist" in rendered
