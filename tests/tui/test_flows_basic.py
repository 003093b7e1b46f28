"""Pilot tests: login, patients, limits."""

from __future__ import annotations

from fesapp.tui.screens.login import LoginScreen
from fesapp.tui.screens.patients import PatientsScreen
from tests.tui.conftest import THERAPIST, THERAPIST_PASSWORD, login, sync

SIZE = (120, 40)


@sync
async def test_login_fails_with_the_store_message_then_succeeds(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot, "demo", "not-the-password")
        assert isinstance(app.screen, LoginScreen)
        message = str(app.screen.query_one("#login-message").render())
        assert "Unknown user name or wrong password." in message
        assert app.actor is None
        await login(pilot, "", "demo-password")  # the user name field still holds "demo"
        assert isinstance(app.screen, PatientsScreen)
        assert app.actor.username == "demo"
