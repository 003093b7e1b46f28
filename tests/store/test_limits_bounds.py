"""Limits against the device ranges and sane clinical bounds, every error at once (issues 12.5,
14.8). Device ranges from the vendor protocol (sciencemode2-protocol-v1.24, Update/Init channel
list mode: pulse width 0 or 20-500 us in the current version, current 0-130 mA)."""

import math
import re

import pytest

from fesapp.session.setup import SessionConfig, SessionConfigError, build_session
from fesapp.store import ChannelLimit, LimitsError
from fesapp.store.limits import limits_errors
from tests.store.factories import example_limits


@pytest.mark.parametrize("step", [0.5, 1.0, 10.0, 19.0, 501.0])
def test_a_ramp_step_the_device_cannot_express_is_refused(step):
    with pytest.raises(LimitsError, match="device cannot deliver less than 20 us"):
        example_limits(max_pulse_width_step_us=step)


@pytest.mark.parametrize("step", [20.0, 80.0, 500.0])
def test_ramp_steps_the_device_can_express_are_accepted(step):
    assert example_limits(max_pulse_width_step_us=step).max_pulse_width_step_us == step


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"max_session_s": 1e9}, "max session length 1e+09 s is above 14400 s"),
        ({"max_trial_s": 3600.0}, "max trial length must be positive and at most 60 s"),
        ({"channels": (ChannelLimit(1, 0.0, 300.0),)}, "a current of 0 mA with a pulse width"),
        ({"channels": (ChannelLimit(1, 40.0, 0.0),)}, "cannot stimulate"),
        ({"channels": (ChannelLimit(1, 0.5, 300.0),)}, "below 1 mA"),
        ({"angle_max_rad": 4.0}, "beyond half a turn"),
        ({"angle_min_rad": -3.5}, "beyond half a turn"),
    ],
)
def test_absurd_limits_are_refused(changes, message):
    with pytest.raises(LimitsError, match=re.escape(message)):
        example_limits(**changes)


def test_a_channel_switched_off_is_zero_current_and_zero_pulse_width():
    assert example_limits(channels=(ChannelLimit(3, 0.0, 0.0),)).channel(3).max_current_ma == 0


def test_every_error_of_a_limits_set_is_reported_at_once():
    with pytest.raises(LimitsError) as err:
        example_limits(
            channels=(ChannelLimit(1, 131.0, 10.0), ChannelLimit(9, 40.0, 300.0)),
            max_frequency_hz=60.0,
            max_pulse_width_step_us=10.0,
            angle_min_rad=float("nan"),
            max_trial_s=0.0,
            max_session_s=1e9,
        )
    errors = err.value.errors
    assert isinstance(errors, list) and len(errors) == 8, errors
    text = str(err.value)
    for part in (
        "131 mA",
        "pulse width 10 us",
        "channel 9 does not exist",
        "60 Hz",
        "change per sample 10 us",
        "minimum must be a finite number",
        "max trial length",
        "1e+09 s",
    ):
        assert part in text
    # the same list without raising, for forms that mark every field
    lim = example_limits()
    assert limits_errors(lim) == []


@pytest.mark.parametrize(
    ("target", "message"),
    [
        (0.0, "below 5 deg"),
        (0.05, "below 5 deg"),
        (3.0, "outside the patient's joint-angle window"),
        (float("nan"), "finite number"),
    ],
)
def test_a_target_angle_the_limits_do_not_allow_is_refused_before_the_rig_opens(
    target, message, tmp_path
):
    from fesapp.demo import open_demo_store

    store, actor, patient_id = open_demo_store(f"sqlite:///{tmp_path}/demo.db")
    try:
        with pytest.raises(SessionConfigError, match=message):
            build_session(store, actor, patient_id, SessionConfig(target_rad=target))
        with store.unit_of_work(actor) as repo:
            assert repo.list_sessions(patient_id) == []  # nothing half-written
    finally:
        store.close()
    assert math.isclose(SessionConfig().target_rad, 2.0)
