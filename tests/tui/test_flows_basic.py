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
        await login(pilot, "demo", "wrong-pass", typed=True)
        assert isinstance(app.screen, LoginScreen)
        message = str(app.screen.query_one("#login-message").render())
        assert "Unknown user name or wrong password." in message
        assert app.actor is None
        await login(pilot, "demo", "demo-password")
        assert isinstance(app.screen, PatientsScreen)
        assert app.actor.username == "demo"


@sync
async def test_create_a_patient_with_a_pseudonym_code(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("ctrl+n")
        app.screen.query_one("#code").value = "P-017"
        await pilot.press("enter")
        await pilot.pause()
        assert isinstance(app.screen, PatientsScreen)
        table = app.screen.query_one("#patients")
        codes = [table.get_row_at(i)[0] for i in range(table.row_count)]
        assert codes == ["DEMO-001", "P-017"]
        # the same code again is refused with the store's message, the dialog stays open
        await pilot.press("ctrl+n")
        app.screen.query_one("#code").value = "P-017"
        await pilot.press("enter")
        await pilot.pause()
        message = str(app.screen.query_one("#new-patient-message").render())
        assert "P-017" in message
    from fesapp.store import Actor

    with seeded.store.unit_of_work(Actor.system("test")) as repo:
        assert [p.code for p in repo.list_patients()] == ["DEMO-001", "P-017"]


async def open_limits(pilot) -> None:
    await pilot.press("enter")  # the first patient, DEMO-001
    await pilot.pause()
    await pilot.press("l")
    await pilot.pause()


@sync
async def test_a_therapist_sees_limits_read_only_and_cannot_save(make_app, seeded):
    from fesapp.tui.screens.limits import LimitsScreen

    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot, THERAPIST, THERAPIST_PASSWORD)
        await open_limits(pilot)
        screen = app.screen
        assert isinstance(screen, LimitsScreen)
        assert screen.query("#read-only")
        assert all(i.disabled for i in screen.query("Input"))
        assert not screen.query("#save")
        await pilot.press("ctrl+s")  # no effect: the binding is not available
        await pilot.pause()
    with seeded.store.unit_of_work(seeded.admin) as repo:
        assert [v.version for v in repo.limits_history(seeded.patient_id)] == [1]


@sync
async def test_an_admin_edits_limits_with_validation_and_audit_rows(make_app, seeded):
    from textual.widgets import Input

    from fesapp.tui.screens.limits import LimitsScreen

    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await open_limits(pilot)
        screen = app.screen
        assert isinstance(screen, LimitsScreen)
        current = screen.query_one("#f-ch1-max_current_ma", Input)
        current.value = "200"  # above the device's 130 mA
        await pilot.press("ctrl+s")
        await pilot.pause()
        message = str(screen.query_one("#limits-message").render())
        assert "outside the device range 0-130 mA" in message
        current.value = "abc"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "'abc' is not a number" in str(screen.query_one("#limits-message").render())
        current.value = "35"
        screen.query_one("#f-max_trial_s", Input).value = "8"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "Saved as version 2" in str(screen.query_one("#limits-message").render())
    with seeded.store.unit_of_work(seeded.admin) as repo:
        versions = repo.limits_history(seeded.patient_id)
        assert [v.version for v in versions] == [1, 2]
        assert versions[-1].channels[0].max_current_ma == 35
        rows = {
            (a.field, a.old_value, a.new_value, a.actor)
            for a in repo.audit_entries("patient_limits", seeded.patient_id)
        }
    assert ("channel[1].max_current_ma", "40.0", "35.0", "demo") in rows
    assert ("max_trial_s", "10.0", "8.0", "demo") in rows
    assert ("version", "1", "2", "demo") in rows


@sync
async def test_search_filters_patients_by_code(make_app, seeded):
    from fesapp.tui import data

    data.create_patient(seeded.store, seeded.admin, "P-017")
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("ctrl+f")
        await pilot.press(*"017")
        await pilot.pause()
        table = app.screen.query_one("#patients")
        assert [table.get_row_at(i)[0] for i in range(table.row_count)] == ["P-017"]


@sync
async def test_new_session_form_names_a_bad_value_and_tests_the_mock_rig(make_app):
    from textual.widgets import Input

    from fesapp.tui.screens.new_session import NewSessionScreen

    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("enter", "s")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, NewSessionScreen)
        screen.query_one("#f-target_deg", Input).value = "170"  # outside the window -20..149°
        await pilot.press("ctrl+s")
        await pilot.pause()
        message = str(screen.query_one("#session-message").render())
        assert "outside the patient's joint-angle window" in message
        assert app.focused is screen.query_one("#f-target_deg")
        assert app.runner is None  # nothing built, nothing connected
        await pilot.press("ctrl+t")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert "mock rig" in str(screen.query_one("#connection-report").render())


@sync
async def test_space_types_and_escape_is_harmless_when_no_session_runs(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.click("#username")
        await pilot.press("a", "space", "b")
        assert app.screen.query_one("#username").value == "a b"
        await pilot.press("escape")  # the e-stop with nothing running: a notice, nothing else
        await pilot.pause()
        assert isinstance(app.screen, LoginScreen) and app.runner is None


@sync
async def test_five_failed_logins_lock_the_account_with_a_clear_message(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        for _ in range(5):
            await login(pilot, THERAPIST, "not-the-password")
        message = str(app.screen.query_one("#login-message").render())
        assert "Too many failed logins. Try again after" in message
        await login(pilot, THERAPIST, THERAPIST_PASSWORD)  # locked: even the right password
        assert isinstance(app.screen, LoginScreen)
        assert "Too many failed logins" in str(app.screen.query_one("#login-message").render())


@sync
async def test_log_out_returns_to_the_login_screen(make_app):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await pilot.press("ctrl+l")
        await pilot.pause()
        assert isinstance(app.screen, LoginScreen) and app.actor is None


@sync
async def test_a_database_without_accounts_says_how_to_create_one(tmp_path):
    from fesapp.store import open_store
    from fesapp.tui.app import FesApp

    with open_store(f"sqlite:///{tmp_path / 'empty.db'}") as store:
        app = FesApp(store)
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause()
            assert "fesapp user add NAME --role admin" in str(
                app.screen.query_one("#no-accounts").render()
            )
            assert not app.screen.query("#demo-credentials")
