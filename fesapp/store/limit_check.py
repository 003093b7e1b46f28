"""Stored safety limits that the current bounds refuse.

Limits are validated when they are saved, but the bounds have tightened since (issue 12: a pulse
width step of at least 20 us; issue 14: a session of at most 4 h, a current with every pulse
width), so a version saved by an older fesapp can violate them. Such a patient cannot start a
session (`SafetyLimits` refuses the stored values). This module reads those versions without
validating them and says, per offending field, what the bound is and which command fixes it;
`fesapp db check` lists them and `fesapp session` names the same when it refuses.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from sqlalchemy import select

from fesapp.store.limits import ChannelLimit, LimitProblem, SafetyLimits, limit_problems
from fesapp.store.models import ChannelLimitRow, LimitsVersion, Patient


def channel_limit_of(row: ChannelLimitRow) -> ChannelLimit:
    """A stored channel row as its value object (not validated: the caller's SafetyLimits is,
    or is not, see `unchecked_limits`)."""
    return ChannelLimit(
        row.channel,
        row.max_current_ma,
        row.max_pulse_width_us,
        row.angle_min_rad,
        row.angle_max_rad,
        row.joint,
    )


def unchecked_limits(version: LimitsVersion) -> SafetyLimits:
    """The stored version as a SafetyLimits *without* validation (only to report problems)."""
    limits = object.__new__(SafetyLimits)
    values = {
        "channels": tuple(
            channel_limit_of(c) for c in sorted(version.channels, key=lambda c: c.channel)
        )
    }
    for f in fields(SafetyLimits):
        if f.name != "channels":
            values[f.name] = getattr(version, f.name)
    for name, value in values.items():
        object.__setattr__(limits, name, value)
    return limits


@dataclass(frozen=True)
class StoredLimitProblem:
    """A problem of a patient's current limits version."""

    patient_code: str
    version: int
    problem: LimitProblem

    @property
    def fix(self) -> str:
        """The command that fixes it (the TUI's limits screen does the same)."""
        field = self.problem.field
        if field is None:
            return f"set new limits for {self.patient_code} in the limits screen (`fesapp`, L)"
        return f"fesapp patient limits {self.patient_code} --set '{field}=<{self.problem.allowed}>'"

    def sentence(self) -> str:
        return (
            f"patient {self.patient_code} limits v{self.version}: {self.problem.message} "
            f"(allowed: {self.problem.allowed}); fix: {self.fix}"
        )


def version_problems(code: str, version: LimitsVersion) -> list[StoredLimitProblem]:
    return [
        StoredLimitProblem(code, version.version, p)
        for p in limit_problems(unchecked_limits(version))
    ]


def current_limit_problems(db, patient_id: int | None = None) -> list[StoredLimitProblem]:
    """Problems of every patient's newest limits version (archived patients too), or of one
    patient's; `db` is a SQLAlchemy Session (a repository's `db`)."""
    newest: dict[int, LimitsVersion] = {}
    query = select(LimitsVersion).order_by(LimitsVersion.patient_id, LimitsVersion.version)
    if patient_id is not None:
        query = query.where(LimitsVersion.patient_id == patient_id)
    for version in db.scalars(query):
        newest[version.patient_id] = version
    codes = dict(db.execute(select(Patient.id, Patient.code)).all())
    out: list[StoredLimitProblem] = []
    for pid in sorted(newest, key=lambda i: codes[i]):
        out.extend(version_problems(codes[pid], newest[pid]))
    return out
