"""The joints of a multi-joint session in its report (issue 25, migration 0009).

A multi-joint trial has one stored `TrialJoint` per joint (its channel, muscle, sensor, its
engine's errors, selected candidate, the patient's own effort k and fitted model) and signals of
shape (n, o): column j is joint j. Here each joint of a trial becomes a `JointTrialReport` with
its own columns of the signals, so that every writer shows a joint as a single-joint trial.
Single-joint sessions have no joints: their reports are exactly as before.

The session's joints and their headings: `fesapp.report.joint_info`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fesapp.report.effort import TrialEffort
from fesapp.report.joint_info import MOVEMENTS, JointInfo, session_joints
from fesapp.report.model import CandidateInfo, FittedModel, SessionReport, TrialReport
from fesapp.store.models import TrialJoint
from fesapp.units import rms_deg

__all__ = [
    "MOVEMENTS", "JointInfo", "JointSummary", "JointTrialReport", "joint_summaries",
    "session_joints", "trial_joints", "worst_joint",
]  # fmt: skip


@dataclass(frozen=True)
class JointTrialReport:
    """One joint of one trial: its engine after the trial and its columns of the signals."""

    info: JointInfo
    error_reference: float | None  # 2-norm over this joint's samples [rad]
    error_intent: float | None
    n_samples: int
    selected: CandidateInfo | None  # this joint's bank candidate (session-wide index)
    effort: TrialEffort  # k_shown, k_se, k_uncertain, k_measured_trial, stim_effect
    fitted: FittedModel | None
    signals: Mapping[str, np.ndarray]  # this joint's column of each (n, o) signal, and time_s

    @property
    def model(self) -> FittedModel | CandidateInfo | None:
        return self.selected if self.fitted is None else self.fitted

    @property
    def rms_error_reference_deg(self) -> float | None:
        return rms_deg(self.error_reference, self.n_samples)

    @property
    def rms_error_intent_deg(self) -> float | None:
        return rms_deg(self.error_intent, self.n_samples)

    def max_of(self, name: str) -> float | int | None:
        values = self.signals.get(name)
        return None if values is None or values.size == 0 else values.max().item()


def joint_columns(signals: Mapping[str, np.ndarray], j: int, o: int) -> dict[str, np.ndarray]:
    """Joint j's column of every (n, o) signal (time_s as it is); other shapes are left out."""
    out: dict[str, np.ndarray] = {}
    for name, values in signals.items():
        if name == "time_s":
            out[name] = values
        elif values.ndim == 2 and values.shape[1] == o:
            out[name] = values[:, j]
    return out


def _fitted(row: TrialJoint) -> FittedModel | None:
    if row.fitted_T is None:
        return None
    return FittedModel(
        row.fitted_zeta, row.fitted_omega, row.fitted_k, row.fitted_k_se, row.fitted_T,
        row.fitted_delay_ms,
    )  # fmt: skip


def trial_joints(
    rows: Sequence[TrialJoint],
    joints: Sequence[JointInfo],
    signals: Mapping[str, np.ndarray],
    n_samples: int,
    bank: Mapping[int, CandidateInfo],
) -> tuple[JointTrialReport, ...]:
    """The joints of one stored trial (empty for a single-joint trial)."""
    o = len(rows)
    by_index = {j.index: j for j in joints}
    return tuple(
        JointTrialReport(
            info=by_index.get(row.joint_index)
            or JointInfo(row.joint_index, row.joint, row.channel, row.muscle, row.sensor),
            error_reference=row.error_reference,
            error_intent=row.error_intent,
            n_samples=n_samples,
            selected=None if row.selected_candidate is None else bank.get(row.selected_candidate),
            effort=TrialEffort(
                k_shown=row.k_shown,
                k_se=row.k_se,
                k_uncertain=row.k_uncertain,
                k_measured_trial=row.k_measured_trial,
                stim_effect=row.stim_effect,
            ),
            fitted=_fitted(row),
            signals=joint_columns(signals, row.joint_index, o),
        )
        for row in rows
    )


@dataclass(frozen=True)
class JointSummary:
    """One joint at the end of a multi-joint session (the summary of the exports): its errors
    in the session's final trial, its controller's last model and the patient's last k."""

    info: JointInfo
    final_trial: int | None  # the last complete trial with a joint's error, as the summary's
    final_rms_reference_deg: float | None  # in that trial
    final_rms_intent_deg: float | None
    model: FittedModel | CandidateInfo | None  # after the last trial that had one
    model_trial: int | None
    effort: TrialEffort | None  # after the last trial with a k
    effort_trial: int | None


def _of(trial: TrialReport | None, info: JointInfo) -> JointTrialReport | None:
    joints = () if trial is None else trial.joints
    return next((j for j in joints if j.info.index == info.index), None)


def joint_summaries(r: SessionReport) -> tuple[JointSummary, ...]:
    """Each joint of a multi-joint session at its end; () for a single-joint session."""
    errors = [t for t in r.trials if t.status == "complete" and any(
        j.error_reference is not None or j.error_intent is not None for j in t.joints
    )]  # fmt: skip
    final = errors[-1] if errors else None
    out = []
    for info in r.joints:
        at = _of(final, info)
        own = [(t.index, j) for t in r.trials if (j := _of(t, info)) is not None]
        models = [(i, j.model) for i, j in own if j.model is not None]
        model_trial, model = models[-1] if models else (None, None)
        efforts = [(i, j.effort) for i, j in own if j.effort.k_shown is not None]
        effort_trial, effort = efforts[-1] if efforts else (None, None)
        out.append(
            JointSummary(
                info,
                None if final is None else final.index,
                None if at is None else at.rms_error_reference_deg,
                None if at is None else at.rms_error_intent_deg,
                model,
                model_trial,
                effort,
                effort_trial,
            )
        )
    return tuple(out)


def worst_joint(trial: TrialReport, attr: str) -> tuple[float, str] | None:
    """The largest of a multi-joint trial's per-joint values `attr` (e.g.
    "rms_error_reference_deg") and its joint's name; None when no joint has one."""
    values = [(v, j.info.joint) for j in trial.joints if (v := getattr(j, attr)) is not None]
    return max(values, key=lambda v: v[0], default=None)
