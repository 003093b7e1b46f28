"""The new-session form's stimulator choice and its connection test (P24 / RehaMove3)."""

from __future__ import annotations

import pytest

from fesapp.demo import DEMO_LIMITS
from fesapp.tui.connection import test_connection as probe_connection
from fesapp.tui.forms import FormError, SessionForm, session_config_from_form
from tests.tui.conftest import login, sync

SIZE = (120, 40)


def test_the_form_carries_the_chosen_stimulator_into_the_session() -> None:
    config = session_config_from_form(SessionForm(device="p24"), DEMO_LIMITS)
    assert config.device == "p24" and config.as_dict()["stimulator"] == "p24"
    assert session_config_from_form(SessionForm(), DEMO_LIMITS).device == "rehastim2"
    with pytest.raises(FormError, match="Stimulator must be one of") as bad:
        session_config_from_form(SessionForm(device="rehamove9"), DEMO_LIMITS)
    assert bad.value.field == "device"


def test_the_mock_connection_test_shows_the_p24_device_id_and_firmware() -> None:
    report = probe_connection("mock", device="p24")
    assert report.ok
    text = "\n".join(report.lines)
    assert "emulated RehaStim P24 / RehaMove3" in text
    assert "device id P24EMU0001, firmware 1.0.9 (ScienceMode 4.0.5)" in text


def test_a_serial_p24_that_answers_is_identified_on_its_port() -> None:
    from drivers.mock.p24 import create_emulator, remove_emulator

    create_emulator("form-probe", device_id="RM3-7", firmware=(3, 2, 1))
    try:
        report = probe_connection(
            "serial", "mock-p24://form-probe", "virtual", "no-such-bus", device="p24", wait_s=0.05
        )
    finally:
        remove_emulator("form-probe")
    stim = [line for line in report.lines if "stimulator on" in line]
    assert stim == [
        "ok    stimulator on mock-p24://form-probe: RehaStim P24 / RehaMove3, device id RM3-7, "
        "firmware 3.2.1 (ScienceMode 4.0.5)"
    ]


@sync
async def test_choosing_the_p24_on_the_screen_tests_and_builds_it(make_app):
    from textual.widgets import RadioButton

    from fesapp.tui.screens.new_session import NewSessionScreen

    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "s")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, NewSessionScreen)
        screen.query_one("#device-p24", RadioButton).value = True
        await pilot.pause()
        assert screen.form().device == "p24"
        await pilot.press("ctrl+t")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert "device id P24EMU0001" in str(screen.query_one("#connection-report").render())
