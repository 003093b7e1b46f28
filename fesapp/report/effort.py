"""The patient's own effort k and the check trials in a session report (clinical mode).

Stored per trial since migration 0005 (fesapp.store.models.Trial); trials of older sessions
and of paper-mode sessions have none, and the report says so instead of showing a number.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fesapp.effort_wording import (
    JointK,
    assistance_note,
    is_check,
    joints_k_sentence,
    k_cell,
    k_sentence,
    percent,
)

NO_K = "not estimated: the session ran in paper mode, or was stored before fesapp recorded it"


@dataclass(frozen=True)
class TrialEffort:
    """After one trial: the patient's k as shown to the therapist, and the trial's assistance."""

    k_shown: float | None = None
    k_se: float | None = None
    k_uncertain: bool | None = None
    k_measured_trial: int | None = None  # session trial index
    check_trial: bool | None = None
    assistance: float | None = None  # fraction of the learned input applied
    stim_effect: float | None = None  # the stimulation's effectiveness g after the trial

    @property
    def sentence(self) -> str:
        return k_sentence(self.k_shown, self.k_se, self.k_uncertain, self.k_measured_trial)

    @property
    def cell(self) -> str:
        return k_cell(self.k_shown, self.k_se, self.k_uncertain) or "-"

    @property
    def is_check(self) -> bool:
        return is_check(self.check_trial, self.assistance)

    @property
    def assistance_cell(self) -> str:
        """'check trial (assistance 70 %)', '100 %' for a normal trial, '-' when unknown."""
        if self.is_check:
            return assistance_note(self.check_trial, self.assistance)
        return "-" if self.assistance is None else percent(self.assistance)

    @property
    def stim_effect_cell(self) -> str:
        """'103 %' of the calibrated map, '-' where not measured (paper mode, older sessions,
        before the first stimulated trial)."""
        return "-" if self.stim_effect is None else percent(self.stim_effect)


NO_EFFORT = TrialEffort()


def trial_effort(trial: object) -> TrialEffort:
    """From a stored `Trial` row (attributes missing on older rows read as None)."""
    return TrialEffort(*(getattr(trial, f, None) for f in TrialEffort.__dataclass_fields__))


def session_effort(efforts: Sequence[tuple[int, TrialEffort]]) -> tuple[int, TrialEffort] | None:
    """The (trial index, effort) of the session's last trial with a k (None: no k at all)."""
    for index, e in reversed(efforts):
        if e.k_shown is not None:
            return index, e
    return None


def session_effort_sentence(
    efforts: Sequence[tuple[int, TrialEffort]],
    joints: Sequence[tuple[int, Sequence[JointK]]] = (),
) -> str:
    """The summary sentence: the k at the end of the session and how many check trials ran.
    A multi-joint session (`joints`: per trial its index and each joint's (name, k, se,
    uncertain)): each joint's k after its last trial with one (`joints_k_sentence`)."""
    if joints:
        text = joints_k_sentence(joints) or NO_K
    else:
        last = session_effort(efforts)
        text = NO_K if last is None else f"after trial {last[0]}: {last[1].sentence}"
    checks = sum(e.is_check for _, e in efforts)
    if checks:
        text += f"; {checks} check trial{'s' if checks > 1 else ''} with reduced assistance"
    return text
