"""Issue 14.3: on the real clock the first sample of a trial is the arm's current angle (at rest
after the reset), not the previous trial's final angle still held by the sensor driver."""

import pytest

from fesapp.session.state import State

pytestmark = pytest.mark.rt  # real clock: starts the real-time process

REST_RAD = 0.05


def test_first_sample_of_a_real_clock_trial_is_the_current_angle(make_runner):
    runner = make_runner(realtime=True)
    checked = 0
    previous = None
    for _ in range(6):  # a loaded machine may abort a trial early (sensor staleness)
        if runner.state is State.SAFE_STOP:
            runner.rearm()
        if not runner.voluntary_done:
            summary = runner.calibrate()
        else:
            if runner.map_source is None:
                runner.confirm_map("test")
            summary = runner.run_trial()
        angle = summary.result.angle[:, 0]
        if previous is not None and previous > 0.2 and len(angle):
            # the arm was reset to rest between the trials: sample 0 is at rest too
            assert abs(angle[0]) < REST_RAD, (previous, angle[:3])
            checked += 1
        previous = float(angle[-1]) if len(angle) else None
        if checked >= 2:
            break
    assert checked >= 1, "no trial followed one that ended away from rest"
