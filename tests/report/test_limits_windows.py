"""The export's safety-limits table names each channel's own joint-angle window (migration
0010) after its current and pulse width; a channel without one reads as before (the version's
window, its own row, applies)."""

from __future__ import annotations

import dataclasses
import math

from fesapp.report import load_report
from fesapp.report.tables import limits_table


def test_a_channels_own_window_is_in_the_limits_table(fixed) -> None:
    report = load_report(fixed.store, fixed.actor, fixed.session_id)
    assert all(c.angle_min_rad is None for c in report.limits.channels)  # stored without one
    rows = dict(limits_table(report).rows)
    assert rows["channel 1"] == "max 40 mA, max 300 us"
    first, second = report.limits.channels
    windowed = dataclasses.replace(
        second, angle_min_rad=math.radians(-30), angle_max_rad=math.radians(70)
    )
    limits = dataclasses.replace(report.limits, channels=(first, windowed))
    rows = dict(limits_table(dataclasses.replace(report, limits=limits)).rows)
    assert rows["channel 2"] == "max 30 mA, max 250 us, angle window -30° .. 70°"
    assert rows["channel 1"] == "max 40 mA, max 300 us"
    assert rows["angle window"] == "-6° .. 126°"  # the version's, for channel 1


def test_the_limits_table_names_the_joint_of_each_channels_window(fixed) -> None:
    report = load_report(fixed.store, fixed.actor, fixed.session_id)
    first, second = report.limits.channels
    wrist = dataclasses.replace(
        second, angle_min_rad=math.radians(-30), angle_max_rad=math.radians(70), joint="wrist"
    )
    elbow = dataclasses.replace(first, joint="elbow")  # named, no window of its own
    limits = dataclasses.replace(report.limits, channels=(elbow, wrist))
    rows = dict(limits_table(dataclasses.replace(report, limits=limits)).rows)
    assert rows["channel 2"] == "max 30 mA, max 250 us, wrist angle window -30° .. 70°"
    assert rows["channel 1"] == "max 40 mA, max 300 us, elbow"
