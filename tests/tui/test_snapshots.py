"""Snapshots of the main screens (pytest-textual-snapshot), deterministic by construction.

Fixed data (the seeded store's clock is fixed, the mock session runs in simulated time with a
deterministic patient), fixed terminal size, no clock on screen, and the focus moved off any
text field so that no cursor is in the picture. Update with `pytest --snapshot-update`.
"""

from __future__ import annotations

from fesapp.session.state import State
from tests.tui.conftest import THERAPIST, THERAPIST_PASSWORD, login, until
from tests.tui.test_session_flows import calibrate, open_live_session

SIZE = (120, 45)


async def no_cursor(pilot) -> None:
    # A screen focuses its first field on mount through a deferred call (and an Input's cursor
    # blinks, so a focused field makes the picture depend on timing): let pending calls run
    # first, then clear the focus, and check that it stayed cleared.
    await pilot.pause()
    pilot.app.screen.set_focus(None)
    await pilot.pause()
    assert pilot.app.screen.focused is None, pilot.app.screen.focused


def test_login_screen_in_demo_mode(snap_compare, make_app):
    assert snap_compare(make_app(), terminal_size=SIZE, run_before=no_cursor)


def test_patients_screen(snap_compare, make_app):
    async def run_before(pilot):
        await login(pilot)
        await no_cursor(pilot)

    assert snap_compare(make_app(), terminal_size=SIZE, run_before=run_before)


def test_patient_page(snap_compare, make_app):
    async def run_before(pilot):
        await login(pilot)
        await pilot.press("enter")
        await no_cursor(pilot)

    assert snap_compare(make_app(), terminal_size=SIZE, run_before=run_before)


def test_limits_read_only_for_a_therapist(snap_compare, make_app):
    async def run_before(pilot):
        await login(pilot, THERAPIST, THERAPIST_PASSWORD)
        await pilot.press("enter", "l")
        await no_cursor(pilot)

    assert snap_compare(make_app(), terminal_size=SIZE, run_before=run_before)


def test_new_session_form(snap_compare, make_app):
    async def run_before(pilot):
        await login(pilot)
        await pilot.press("enter", "s")
        await no_cursor(pilot)

    assert snap_compare(make_app(), terminal_size=SIZE, run_before=run_before)


def test_live_session_after_three_trials(snap_compare, make_app):
    async def run_before(pilot):
        runner = await open_live_session(pilot)
        await calibrate(pilot, runner)
        for n in (2, 3, 4):
            await pilot.press("t")
            await until(pilot, lambda n=n: runner.state is State.READY and len(runner.trials) == n)
        await pilot.pause(0.3)  # one more poll of the screen

    assert snap_compare(make_app(), terminal_size=SIZE, run_before=run_before)


def test_history_of_a_session(snap_compare, make_app, seeded):
    from tests.tui.test_history_export import open_history, recorded_session

    recorded_session(seeded, trials=2)

    async def run_before(pilot):
        await open_history(pilot)
        await no_cursor(pilot)

    assert snap_compare(make_app(), terminal_size=SIZE, run_before=run_before)
