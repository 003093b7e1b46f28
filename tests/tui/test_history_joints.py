"""The history screen's session line and error chart of a multi-joint session (issue 25): each
joint's k, and the worst joint's RMS error (a trial's own norm runs over every joint's samples,
which read as one joint's RMS would overstate it by the square root of the joint count)."""

from __future__ import annotations

import math

from fesapp.tui.data import JointRow, TrialRow
from fesapp.tui.screens.history import session_k_sentence, trial_error_deg
from fesapp.units import rms_deg

N = 400


def _trial(index: int, joints: tuple[JointRow, ...], **kw) -> TrialRow:
    norms = [j.error_reference for j in joints if j.error_reference is not None]
    total = math.sqrt(sum(n * n for n in norms)) if norms else None  # over every joint's samples
    return TrialRow(index, "complete", N, total, None, False, None, "", joints=joints, **kw)


def _joint(name: str, ref: float | None, k: float | None, se: float = 0.02) -> JointRow:
    return JointRow(name, None, k, se, False, True, ref)


def test_a_multi_joint_trial_charts_its_worst_joint() -> None:
    t = _trial(
        1, (_joint("shoulder", 0.5, 0.4), _joint("elbow", 1.0, 0.3), _joint("wrist", 0.25, 0.5))
    )
    assert trial_error_deg(t) == rms_deg(1.0, N)  # the elbow's
    assert rms_deg(t.error_reference, N) > trial_error_deg(t)  # what the chart read before
    aborted = _trial(2, (_joint("shoulder", None, 0.4), _joint("elbow", None, 0.3)))
    assert trial_error_deg(aborted) is None
    single = TrialRow(3, "complete", N, 0.5, None, False, 1, "")
    assert trial_error_deg(single) == rms_deg(0.5, N)


def test_the_session_line_has_each_joints_k() -> None:
    trials = [
        _trial(0, (_joint("shoulder", 1.0, 0.41), _joint("elbow", 1.0, 0.3))),
        _trial(1, (_joint("shoulder", 0.5, 0.4, 0.001), _joint("elbow", 0.5, 0.25))),
        _trial(2, (_joint("shoulder", None, None), _joint("elbow", None, None))),
    ]
    assert session_k_sentence(trials) == (
        "Patient's own effort k after trial 1: shoulder 0.40 ± <0.01 · elbow 0.25 ± 0.02"
    )
    # a joint without a k in the last trial that has one: its own last k, named so
    trials[1] = _trial(1, (_joint("shoulder", 0.5, 0.4, 0.001), _joint("elbow", 0.5, None)))
    assert session_k_sentence(trials) == (
        "Patient's own effort k: shoulder 0.40 ± <0.01 (after trial 1) · elbow 0.30 ± 0.02 "
        "(after trial 0)"
    )
    single = [TrialRow(1, "complete", N, 0.5, None, False, 1, "", k_shown=0.3, k_se=0.02)]
    assert session_k_sentence(single) == "Patient's own effort k 0.30 ± 0.02"
