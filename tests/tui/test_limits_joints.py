"""The limits editor's joint field per channel (the joint that channel's muscle moves, so its
window is that joint's): empty is none, a name not a joint or a joint on two channels is named
at its field, a saved joint is stored as a new version; the patient page shows it."""

from __future__ import annotations

from textual.widgets import Input

from fesapp.demo import DEMO_LIMITS
from fesapp.tui.forms import limits_form_values, limits_from_form, limits_problems
from tests.tui.conftest import login, sync
from tests.tui.test_flows_basic import open_limits
from tests.tui.test_session_flows import SIZE


def test_joints_round_trip_through_the_form():
    values = limits_form_values(DEMO_LIMITS)
    assert [values[f"ch{c}.joint"] for c in (1, 2, 3)] == ["elbow", "shoulder", "wrist"]
    assert limits_from_form(values, (1, 2, 3), DEMO_LIMITS) == DEMO_LIMITS
    cleared = limits_from_form(values | {"ch3.joint": " "}, (1, 2, 3), DEMO_LIMITS)
    assert cleared.channel(3).joint is None and cleared.channel_of("wrist") is None
    typed = limits_from_form(values | {"ch3.joint": "None"}, (1, 2, 3), DEMO_LIMITS)
    assert typed.channel(3).joint is None
    moved = values | {"ch2.joint": "Wrist ", "ch3.joint": "shoulder"}
    assert limits_from_form(moved, (1, 2, 3), DEMO_LIMITS).channel_of("wrist") == 2


def test_a_bad_joint_is_named_at_its_field():
    values = limits_form_values(DEMO_LIMITS)
    (problem,) = limits_problems(values | {"ch2.joint": "knee"}, (1, 2, 3), DEMO_LIMITS)
    assert problem.field == "ch2.joint"
    assert "Channel 2 joint: 'knee' is not a joint: give shoulder, elbow, wrist" in str(problem)
    (problem,) = limits_problems(values | {"ch3.joint": "elbow"}, (1, 2, 3), DEMO_LIMITS)
    assert problem.field == "ch3.joint"
    assert str(problem).startswith("Channel 3 names the elbow, as channel 1 does")


@sync
async def test_an_admin_names_a_channels_joint_in_the_editor(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await open_limits(pilot)
        screen = app.screen
        wrist = screen.query_one("#f-ch3-joint", Input)
        assert wrist.value == "wrist" and "empty (none)" in wrist.placeholder
        wrist.value = "hip"
        await pilot.press("ctrl+s")
        await pilot.pause()
        message = str(screen.query_one("#limits-message").render())
        assert "Not saved (1 problem)" in message and "'hip' is not a joint" in message
        assert app.focused is wrist and wrist.has_class("-invalid")
        wrist.value = ""
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "Saved as version 2" in str(screen.query_one("#limits-message").render())
    with seeded.store.unit_of_work(seeded.admin) as repo:
        (_, second) = repo.limits_history(seeded.patient_id)
        joints = {c.channel: c.joint for c in second.channels}
    assert joints == {1: "elbow", 2: "shoulder", 3: None}
