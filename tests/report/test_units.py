"""The shared conversions and sentences (fesapp.units, fesapp.wording) and the figure axes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fesapp import figures
from fesapp.units import fmt_deg, fmt_rms_deg, fmt_uc, model_params_text, rms_deg, rms_from_norm
from fesapp.wording import abort_reason_sentence, event_sentence, next_step


def test_rms_from_the_papers_norm():
    e = np.full(400, 0.05)  # a constant 0.05 rad error over a 4 s trial
    norm = float(np.linalg.norm(e))
    assert rms_from_norm(norm, 400) == pytest.approx(0.05)
    assert rms_deg(norm, 400) == pytest.approx(math.degrees(0.05))
    assert fmt_rms_deg(norm, 400) == "2.9°"
    assert rms_deg(None, 400) is None and fmt_rms_deg(None, 400) == ""
    assert rms_from_norm(1.0, 0) is None


def test_degrees_charge_and_model_text():
    assert fmt_deg(math.pi / 2) == "90.0°"
    assert fmt_uc(1.061e7) == "10610 uC" and fmt_uc(70.96) == "0.071 uC"
    assert model_params_text(0.7, 5, 0.3, 300, 0.01) == "ζ 0.7 · ω 5 rad/s · k 0.3 · T 3.00 s"


def test_aborts_and_events_read_as_sentences():
    reason = "sensor-timeout: last angle sample is 35.0 ms old (limit 20 ms)"
    text = abort_reason_sentence(reason)
    assert text.startswith("The elbow-angle sensor stopped sending") and "35.0 ms" in text
    assert "encoder cable" in next_step("sensor-timeout")
    assert abort_reason_sentence("something-new: x") == "something-new: x"  # never invented
    clipped = {"channel": 1, "kind": "pulse_limit", "first_sample": 12, "count": 3,
               "max_requested_us": 410, "limit_us": 300}  # fmt: skip
    assert event_sentence("clipped", clipped) == (
        "Channel 1: the controller asked for up to 410 us; held at the pulse-width limit "
        "300 us for 3 samples from sample 12."
    )
    ramp = {"detail": "stimulation calibration", "status": "complete",
            "ramp": {"motor_threshold_us": 70, "target_us": 190, "threshold_us": 61.6,
                     "gain_us": 84.2, "reached_rad": 2.0}}  # fmt: skip
    assert "first moved at 70 us, the target movement at 190 us" in event_sentence("note", ramp)
    estop = {"kind": "estop", "detail": "e-stop key", "fault_at_s": 1.0, "stop_written_at_s": 1.002}
    assert event_sentence("estop", estop) == (
        "Stopped with the e-stop. Detail: e-stop key. Stop command sent 2 ms after the fault."
    )
    # any other event's detail: angles in degrees too, never radians (rad/s stays)
    violation = {"reason": "angle-window: angle 2.31 rad above the limit 2.2 rad", "w": "5 rad/s"}
    assert event_sentence("violation", violation) == (
        "Violation: reason angle-window: angle 132.4° above the limit 126.1°, w 5 rad/s."
    )


def test_simulation_stimulation_axis_never_goes_below_zero():
    t = np.linspace(0, 1, 50)
    u = np.linspace(-1, 1, 50)[:, None]
    zero = np.zeros((50, 1))
    trial = {"trial": 1, "intention": zero, "reference": zero, "voluntary": zero, "angle": zero,
             "input": u}  # fmt: skip
    fig = figures.trials_figure(t, [trial])
    stim_axis = fig.axes[1]
    assert stim_axis.get_ylim()[0] == 0.0
    assert "FES u" not in stim_axis.get_ylabel() and "model units" in stim_axis.get_ylabel()
    assert min(stim_axis.get_lines()[0].get_ydata()) == 0.0


def test_angles_in_technical_details_read_in_degrees():
    from fesapp.wording import degrees_text

    text = degrees_text("angle 2.650 rad outside [-0.350, 2.600] rad; omega 5 rad/s")
    assert text == "angle 151.8° outside [-20.1°, 149.0°]; omega 5 rad/s"
    reason = "angle-out-of-range: angle 2.650 rad outside [-0.350, 2.600] rad"
    assert abort_reason_sentence(reason).endswith("(angle 151.8° outside [-20.1°, 149.0°])")
