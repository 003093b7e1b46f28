"""The patient's own effort k and the check trials, in the words a therapist reads.

k is the patient's voluntary contribution to the movement in the controller's model (0: none,
1: the whole intended movement); the clinical mode measures it continuously and says when the
data do not determine it (fesapp.control.clinical.KReport). A check trial applies only a
fraction of the learned stimulation so that the patient's own share stays measurable. Screens,
the headless session line and the reports use these sentences. No Textual or matplotlib.
"""

from __future__ import annotations

from collections.abc import Iterable

K_LABEL = "Patient's own effort k"


def percent(fraction: float) -> str:
    """0.7 -> '70 %'."""
    return f"{round(100 * fraction):d} %"


def _pm(se: float | None) -> str:
    """' ± 0.02'; an error below the shown digits as ' ± <0.01' (not a false '± 0.00')."""
    if se is None:
        return ""
    return f" ± {se:.2f}" if se >= 0.005 else " ± <0.01"


def k_sentence(
    k: float | None,
    se: float | None = None,
    uncertain: bool | None = None,
    measured_on: int | None = None,
) -> str:
    """'Patient's own effort k 0.30 ± 0.01 (measured on trial 16)', or the k flagged as
    uncertain: measured long ago (its error grows with the trials since, as the patient's
    effort may have changed) or contradicted since ('... — uncertain: last measured on trial
    16, it may have changed since'), or not determined by the data at all; '' when there is
    no k (paper mode, or no complete trial yet)."""
    if k is None:
        return ""
    if uncertain and measured_on is not None:
        return (
            f"{K_LABEL} {k:.2f}{_pm(se)} — uncertain: last measured on trial {measured_on}, "
            "it may have changed since"
        )
    if uncertain:
        return f"{K_LABEL} {k:.2f} — uncertain: the data do not determine it yet"
    text = f"{K_LABEL} {k:.2f}{_pm(se)}"
    return text + ("" if measured_on is None else f" (measured on trial {measured_on})")


def k_cell(k: float | None, se: float | None = None, uncertain: bool | None = None) -> str:
    """A table cell: '0.30 ± 0.01', '1.15 uncertain', or ''."""
    if k is None:
        return ""
    if uncertain:
        return f"{k:.2f} uncertain"
    return f"{k:.2f}{_pm(se)}"


# a joint's k as the screens and reports show it: (joint, k, standard error, uncertain)
JointK = tuple[str, float | None, float | None, bool | None]


def joints_k_cells(joints: Iterable[JointK]) -> str:
    """A multi-joint trial's k per joint: 'shoulder 0.40 ± <0.01 · elbow 0.30 uncertain' (a
    joint without a k left out; '' if none)."""
    return " · ".join(f"{name} {k_cell(k, se, u)}" for name, k, se, u in joints if k is not None)


def joints_k_sentence(trials: Iterable[tuple[int, Iterable[JointK]]]) -> str:
    """A multi-joint session's k at its end, from (trial index, its joints' k) in order: each
    joint's of its last trial with one, 'after trial 4: shoulder 0.40 ± <0.01 · elbow 0.22 ±
    0.01' (the trial named per joint where they differ); '' when no joint has a k."""
    last: dict[str, tuple[int, JointK]] = {}
    for index, joints in trials:
        last |= {j[0]: (index, j) for j in joints if j[1] is not None}
    at = {index for index, _ in last.values()}
    if len(at) == 1:
        return f"after trial {at.pop()}: " + joints_k_cells(j for _, j in last.values())
    return " · ".join(f"{joints_k_cells([j])} (after trial {i})" for i, j in last.values())


def is_check(check_trial: bool | None, assistance: float | None) -> bool:
    """A trial with reduced assistance (a check trial, or any trial below the full input)."""
    return bool(check_trial) or (assistance is not None and assistance < 1.0)


def assistance_note(check_trial: bool | None, assistance: float | None) -> str:
    """'check trial (assistance 70 %)' for a trial with reduced assistance, else ''."""
    if not is_check(check_trial, assistance):
        return ""
    return "check trial" + ("" if assistance is None else f" (assistance {percent(assistance)})")


def next_check_sentence(next_check: bool, next_assistance: float) -> str:
    """Before a check trial, what will happen, in one sentence ('' before a normal trial)."""
    if not next_check:
        return ""
    return (
        f"Next trial is a check trial: assistance is reduced to {percent(next_assistance)} "
        "so the patient's own effort can be measured."
    )


def stimulation_effect(gain: float | None) -> str:
    """The stimulation's effectiveness g as the therapist reads it: how much the muscle moves
    per unit of stimulation against what the ramp's map predicted (100 %: as calibrated; it
    falls with FES fatigue, or when an electrode loosens). Empty without a fit."""
    if gain is None:
        return ""
    return f"stimulation effect {percent(gain)} of the calibrated map"
