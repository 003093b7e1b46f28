"""Pilot tests of the forms: the first field focused, all limit errors at once with the bounds
shown, unsaved limit edits never dropped silently, pseudonym codes only."""

from __future__ import annotations

import math

from textual.widgets import Input

from fesapp.tui.screens.confirm import ConfirmScreen
from fesapp.tui.screens.limits import LimitsScreen
from fesapp.tui.screens.new_session import NewSessionScreen
from fesapp.tui.screens.patient import PatientScreen
from fesapp.tui.screens.patients import NewPatientScreen
from tests.tui.conftest import login, sync, until
from tests.tui.test_flows_basic import open_limits
from tests.tui.test_session_flows import SIZE, LiveSessionScreen


@sync
async def test_new_session_form_opens_with_the_target_focused_and_typing_counts(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "s")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, NewSessionScreen)
        target = screen.query_one("#f-target_deg", Input)
        assert app.focused is target
        await pilot.press(*"90")  # typed at once, replacing the selected default
        assert target.value == "90"
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, LiveSessionScreen), what="live")
        assert math.isclose(app.runner.engine.config.kernel[0], math.radians(90))


@sync
async def test_limits_show_their_bounds_and_every_error_at_once(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await open_limits(pilot)
        screen = app.screen
        assert isinstance(screen, LimitsScreen)
        bounds = str(screen.query_one("#limits-bounds").render())
        assert "0-130 mA" in bounds and "20-500 us" in bounds and "1-50 Hz" in bounds
        assert screen.query_one("#f-angle_max_deg", Input).value == "149"  # degrees shown
        screen.query_one("#f-ch1-max_current_ma", Input).value = "200"
        screen.query_one("#f-max_frequency_hz", Input).value = "abc"
        screen.query_one("#f-angle_min_deg", Input).value = "160"
        await pilot.press("ctrl+s")
        await pilot.pause()
        message = str(screen.query_one("#limits-message").render())
        assert "Not saved (3 problems)" in message
        assert "outside the device range 0-130 mA" in message
        assert "'abc' is not a number" in message
        assert "minimum 160° must be below its maximum 149°" in message
        assert app.focused is screen.query_one("#f-ch1-max_current_ma")
        assert screen.query_one("#f-max_frequency_hz").has_class("-invalid")


@sync
async def test_unsaved_limit_edits_are_kept_or_dropped_only_when_asked(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await open_limits(pilot)
        screen = app.screen
        await pilot.press("ctrl+b")  # nothing edited: back at once
        await pilot.pause()
        assert isinstance(app.screen, PatientScreen)
        await pilot.press("l")
        await pilot.pause()
        screen = app.screen
        screen.query_one("#f-max_trial_s", Input).value = "7"
        await pilot.press("ctrl+b")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("n")  # keep editing
        await pilot.pause()
        assert app.screen is screen and screen.query_one("#f-max_trial_s", Input).value == "7"
        await pilot.press("ctrl+b", "y")  # drop the edits and leave
        await pilot.pause()
        assert isinstance(app.screen, PatientScreen)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert len(repo.limits_history(seeded.patient_id)) == 1  # nothing saved


@sync
async def test_a_name_is_refused_as_a_patient_code(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("ctrl+n")
        await pilot.pause()
        assert isinstance(app.screen, NewPatientScreen)
        await pilot.press(*"John Smith")  # the code field has the focus: typing goes in
        await pilot.press("enter")
        await pilot.pause()
        assert isinstance(app.screen, NewPatientScreen)
        assert "never a name" in str(app.screen.query_one("#new-patient-message").render())
        app.screen.query_one("#code", Input).value = "P-017"
        await pilot.press("enter")
        await pilot.pause()
        assert not isinstance(app.screen, NewPatientScreen)
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert [p.code for p in repo.list_patients()] == ["DEMO-001", "P-017"]
