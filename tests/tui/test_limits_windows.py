"""The limits editor's per-channel joint-angle windows: optional fields in degrees (empty: the
patient's window applies), each bad one named at once (one end only, a non-number, minimum not
below maximum, beyond half a turn), a saved window stored in radians as a new version; the
patient page shows each channel's window."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import pytest
from textual.widgets import Input

from fesapp.demo import DEMO_LIMITS
from fesapp.store import ChannelLimit, LimitsError
from fesapp.tui.data import limits_lines
from fesapp.tui.forms import FormError, limits_form_values, limits_from_form, limits_problems
from tests.tui.conftest import login, sync
from tests.tui.test_flows_basic import open_limits
from tests.tui.test_session_flows import SIZE

R = math.radians


def test_windows_round_trip_through_the_form_with_exact_radians():
    values = limits_form_values(DEMO_LIMITS)
    assert (values["ch1.angle_min_deg"], values["ch1.angle_max_deg"]) == ("-10", "145")
    assert (values["ch3.angle_min_deg"], values["ch3.angle_max_deg"]) == ("-30", "70")
    assert limits_from_form(values, (1, 2, 3), DEMO_LIMITS) == DEMO_LIMITS
    cleared = limits_from_form(
        values | {"ch2.angle_min_deg": " ", "ch2.angle_max_deg": ""}, (1, 2, 3), DEMO_LIMITS
    )
    assert cleared.channel(2).angle_min_rad is None
    assert cleared.angle_window(2) == (DEMO_LIMITS.angle_min_rad, DEMO_LIMITS.angle_max_rad)
    typed = limits_from_form(values | {"ch3.angle_max_deg": "60.5"}, (1, 2, 3), DEMO_LIMITS)
    assert typed.angle_window(3) == (R(-30), R(60.5))
    none = replace(DEMO_LIMITS, channels=(ChannelLimit(1, 40, 400),))
    assert limits_form_values(none)["ch1.angle_min_deg"] == ""


@pytest.mark.parametrize(
    ("change", "field", "error", "message"),
    [
        ({"ch3.angle_max_deg": ""}, "ch3.angle_max_deg", FormError,
         "channel 3 joint-angle window: a minimum without a maximum: give both, or leave both"),
        ({"ch3.angle_min_deg": ""}, "ch3.angle_min_deg", FormError, "a maximum without a minimum"),
        ({"ch3.angle_min_deg": "abc"}, "ch3.angle_min_deg", FormError,
         "channel 3 joint-angle window minimum: 'abc' is not a number"),
        ({"ch3.angle_min_deg": "70"}, "ch3.angle_min_deg", FormError,
         "channel 3 joint-angle window minimum 70° must be below its maximum 70°"),
        ({"ch3.angle_max_deg": "200"}, "ch3.angle_max_deg", LimitsError,
         "channel 3 joint-angle window maximum 200° is beyond half a turn (+-180°)"),
    ],
)  # fmt: skip
def test_every_bad_window_is_named_at_its_field(change, field, error, message):
    values = limits_form_values(DEMO_LIMITS) | change
    with pytest.raises(error, match=re.escape(message)):
        limits_from_form(values, (1, 2, 3), DEMO_LIMITS)
    (problem,) = limits_problems(values, (1, 2, 3), DEMO_LIMITS)
    assert problem.field == field and message in str(problem)


def test_the_patient_page_shows_each_channels_own_window():
    channels = (*DEMO_LIMITS.channels[:2], ChannelLimit(3, 40, 400))
    lines = dict(limits_lines(replace(DEMO_LIMITS, channels=channels)))
    assert lines["Channel 1"] == "≤ 40 mA, ≤ 400 us, elbow -10° .. 145°"  # its joint, window
    assert lines["Channel 3"] == "≤ 40 mA, ≤ 400 us"  # the patient's window applies
    unnamed = replace(DEMO_LIMITS.channel(2), joint=None)
    lines = dict(limits_lines(replace(DEMO_LIMITS, channels=(unnamed,))))
    assert lines["Channel 2"] == "≤ 40 mA, ≤ 400 us, -10° .. 150°"  # a window naming no joint
    named = ChannelLimit(3, 40, 400, joint="wrist")
    assert dict(limits_lines(replace(DEMO_LIMITS, channels=(named,))))["Channel 3"] == (
        "≤ 40 mA, ≤ 400 us, wrist"  # named, the patient's window
    )
    assert lines["Joint-angle window"] == "-20° .. 149°"


@sync
async def test_an_admin_sets_a_channel_window_in_the_editor(make_app, seeded):
    app = make_app()
    async with app.run_test(size=SIZE) as pilot:
        await login(pilot)
        await open_limits(pilot)
        screen = app.screen
        lo = screen.query_one("#f-ch3-angle_min_deg", Input)
        hi = screen.query_one("#f-ch3-angle_max_deg", Input)
        assert (lo.value, hi.value) == ("-30", "70")
        assert screen.query_one("#f-ch2-angle_min_deg", Input).placeholder.startswith("empty")
        lo.value, hi.value = "60", "-40"
        screen.query_one("#f-ch2-angle_max_deg", Input).value = ""  # one end only
        screen.query_one("#f-ch1-angle_max_deg", Input).value = "190"
        await pilot.press("ctrl+s")
        await pilot.pause()
        message = str(screen.query_one("#limits-message").render())
        assert "Not saved (3 problems)" in message
        assert "channel 1 joint-angle window maximum 190° is beyond half a turn" in message
        assert "channel 2 joint-angle window: a minimum without a maximum" in message
        assert "channel 3 joint-angle window minimum 60° must be below its maximum -40°" in message
        assert app.focused is screen.query_one("#f-ch1-angle_max_deg")
        assert lo.has_class("-invalid")
        screen.query_one("#f-ch1-angle_max_deg", Input).value = "145"
        screen.query_one("#f-ch2-angle_min_deg", Input).value = ""  # channel 2: the patient's
        lo.value, hi.value = "-40", "60"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "Saved as version 2" in str(screen.query_one("#limits-message").render())
    with seeded.store.unit_of_work(seeded.admin) as repo:
        (_, second) = repo.limits_history(seeded.patient_id)
        windows = {c.channel: (c.angle_min_rad, c.angle_max_rad) for c in second.channels}
        rows = {a.field for a in repo.audit_entries("patient_limits", seeded.patient_id)}
    assert windows == {
        1: DEMO_LIMITS.angle_window(1),  # left as shown: its exact radians
        2: (None, None),
        3: (R(-40), R(60)),
    }
    assert {"channel[3].angle_min_rad", "channel[2].angle_max_rad"} <= rows
