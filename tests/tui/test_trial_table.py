"""The trial tables at 120x40: every header and cell whole on screen, and one k per trial.

The grid candidate's k (an internal choice of the controller) once sat in a "Selected model"
column next to the patient's own effort k; a therapist read two k for the same trial. Now the
patient's k is the only k, and the controller's model shows as its movement duration.
"""

from __future__ import annotations

import re

from textual.widgets import DataTable

from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.setup import SessionConfig, build_session
from fesapp.session.state import State
from fesapp.tui.screens.history import HistoryScreen
from fesapp.tui.screens.live import LiveSessionScreen
from fesapp.tui.widgets.trial_table import TRIAL_COLUMNS
from tests.tui.conftest import sync, until
from tests.tui.test_history_export import open_history
from tests.tui.test_session_flows import calibrate, open_live_session

SIZE = (120, 40)
A_K = re.compile(r"\bk\b")  # "k" as a word


def screen_lines(table: DataTable) -> list[str]:
    """The table's lines as drawn (header first), clipped to what the terminal shows."""
    return [table.render_line(y).text for y in range(table.size.height)]


def assert_whole_and_one_k(table: DataTable) -> None:
    assert [str(c.label) for c in table.columns.values()] == list(TRIAL_COLUMNS)
    # nothing to scroll sideways: every column is inside the terminal's 120 columns
    assert table.virtual_size.width <= table.scrollable_content_region.width, (
        table.virtual_size,
        table.scrollable_content_region,
    )
    # and still with a vertical scroll bar (a long session)
    widths = sum(c.get_render_width(table) for c in table.columns.values())
    assert widths + table.styles.scrollbar_size_vertical <= table.size.width, widths
    lines = screen_lines(table)
    header = lines[0]
    for label in TRIAL_COLUMNS:
        assert label in header, (label, header)
    text = "\n".join(lines)
    for i in range(table.row_count):
        for cell in table.get_row_at(i):
            for word in str(cell).split():  # a wrapped note: each of its words on screen
                assert word in text, (word, text)
    # one k per trial: the header names one k ("Patient's k"), no cell shows another one
    assert len(A_K.findall(header)) == 1 and "Patient's k" in header, header
    assert not any(A_K.search(line) for line in lines[1:]), text
    assert not any("ζ" in line or "ω" in line for line in lines), text


@sync
async def test_live_trial_table_fits_120_columns_with_one_k(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        runner = await open_live_session(pilot)
        await calibrate(pilot, runner)
        for n in (2, 3):
            await pilot.press("t")
            await until(pilot, lambda n=n: runner.state is State.READY and len(runner.trials) == n)
        await pilot.pause(0.3)
        screen = app.screen
        assert isinstance(screen, LiveSessionScreen)
        table = screen.query_one("#trials", DataTable)
        assert table.row_count == 3
        assert_whole_and_one_k(table)
        row = table.get_row_at(2)
        assert row[5].split()[0].replace(".", "").isdigit()  # the patient's k, with its error
        assert re.fullmatch(r"\d+\.\d\d( new model)?", row[6]), row[6]  # movement [s]
        # the model panel names no k either: the effort line above it is the only k
        assert not A_K.search(str(screen.query_one("#model").render()))
        # the controller's ranking says its k is the bank's, and fits its panel
        ranking = screen.query_one("#residuals", DataTable)
        header = screen_lines(ranking)[0]
        assert "bank k" in header and "T [s]" in header, header
        assert ranking.virtual_size.width <= ranking.scrollable_content_region.width


@sync
async def test_history_trial_table_fits_120_columns_with_one_k(make_app, seeded):
    runner = build_session(seeded.store, seeded.admin, seeded.patient_id, SessionConfig())
    try:
        runner.calibrate()
        runner.confirm_map("test")
        runner.run_trial()
        runner.fault_plan = FaultPlan([FaultSpec("sensor-dropout", 2, 1.0)], 0.01)
        runner.run_trial()  # aborted: the longest note, wrapped
        runner.rearm()
        runner.run_trial()
        runner.end("completed")
    finally:
        runner.close()
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot)
        screen = app.screen
        assert isinstance(screen, HistoryScreen)
        table = screen.query_one("#trials", DataTable)
        assert table.row_count == 4
        note = table.get_row_at(2)[TRIAL_COLUMNS.index("Note")]
        assert "sensor stopped sending" in note
        assert table.rows[table.coordinate_to_cell_key((2, 0)).row_key].height > 1  # wrapped
        assert_whole_and_one_k(table)
