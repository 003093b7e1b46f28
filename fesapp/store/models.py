"""SQLAlchemy 2 models of the clinical store (one class per table).

Conventions:
- Timestamps are `UTCDateTime`: timezone-aware UTC datetimes in Python, stored as naive UTC, so
  SQLite and PostgreSQL give back the same values.
- Rows of limits, trials, signals, events and audit are never updated after they are written;
  patients, identities, therapists and sessions change only through the repository, which writes
  an `AuditEntry` per changed field in the same transaction.
- Signals and residuals are typed binary arrays (see `fesapp.store.arrays`): `data`, `dtype`,
  `shape`; use `.array()` to decode.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

import numpy as np
from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    Date,
    DateTime,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

from fesapp.store.arrays import decode_array
from fesapp.store.limits import JOINT_NAMES
from fesapp.store.statuses import SESSION_STATUSES, TRIAL_STATUSES  # one definition

# Named constraints make migrations (and SQLite batch mode) deterministic.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

ROLES = ("therapist", "admin")
# The per-sample signals of a trial; a complete trial has every one of them.
SIGNAL_NAMES = (
    "time_s",
    "reference",
    "angle",
    "applied_input",
    "pulse_width_us",
    "current_ma",
    "voluntary_effort",
)
# Stored when known, never required: the intended movement B* r~ (simulated patients only).
OPTIONAL_SIGNAL_NAMES = ("intention",)
# Clinical record (migration 0004): body sides, skin states of the skin check, the default
# comfort limit (a rating at or above it on the 0-10 numeric rating scale asks to continue).
SIDES = ("left", "right")
SKIN_STATES = ("intact", "redness", "irritation", "lesion")
DEFAULT_COMFORT_LIMIT = 7


class UTCDateTime(TypeDecorator[dt.datetime]):
    """Aware UTC datetime in Python, naive UTC in the database."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: store only timezone-aware datetimes")
        return value.astimezone(dt.UTC).replace(tzinfo=None)

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        return None if value is None else value.replace(tzinfo=dt.UTC)


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Therapist(Base):
    """A user account. `role` is 'therapist' (runs sessions) or 'admin' (limits, accounts)."""

    __tablename__ = "therapists"
    __table_args__ = (CheckConstraint(_in("role", ROLES), name="role"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    active: Mapped[bool] = mapped_column(Boolean, default=True)
    failed_logins: Mapped[int] = mapped_column(Integer, default=0)
    locked_until: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)


class Patient(Base):
    """A patient known only by a pseudonym code; names live in `PatientIdentity`.

    `comfort_limit`: a comfort rating (0-10 NRS) at or above it asks whether to continue.
    `archived_at`: set when archived (hidden from lists, kept; an admin may restore it).
    """

    __tablename__ = "patients"
    __table_args__ = (
        CheckConstraint("comfort_limit >= 0 AND comfort_limit <= 10", name="comfort_limit"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    comfort_limit: Mapped[int] = mapped_column(
        Integer, default=DEFAULT_COMFORT_LIMIT, server_default=str(DEFAULT_COMFORT_LIMIT)
    )
    archived_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)

    limits_versions: Mapped[list[LimitsVersion]] = relationship(
        back_populates="patient", order_by="LimitsVersion.version"
    )


class PatientIdentity(Base):
    """Identifying details, optional. Exports and reports must never read this table."""

    __tablename__ = "patient_identities"

    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"), primary_key=True)
    full_name: Mapped[str | None] = mapped_column(String(200))
    date_of_birth: Mapped[dt.date | None] = mapped_column(Date)


class LimitsVersion(Base):
    """One immutable version of a patient's safety limits; `version` counts from 1."""

    __tablename__ = "limits_versions"
    __table_args__ = (
        UniqueConstraint("patient_id", "version"),
        CheckConstraint("max_frequency_hz >= 1 AND max_frequency_hz <= 50", name="frequency"),
        CheckConstraint(
            "max_pulse_width_step_us > 0 AND max_pulse_width_step_us <= 500", name="ramp"
        ),
        CheckConstraint("angle_min_rad < angle_max_rad", name="angle_window"),
        CheckConstraint("max_trial_s > 0 AND max_session_s >= max_trial_s", name="durations"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"))
    version: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("therapists.id"))
    max_frequency_hz: Mapped[float] = mapped_column(Float)
    max_pulse_width_step_us: Mapped[float] = mapped_column(Float)
    angle_min_rad: Mapped[float] = mapped_column(Float)
    angle_max_rad: Mapped[float] = mapped_column(Float)
    max_trial_s: Mapped[float] = mapped_column(Float)
    max_session_s: Mapped[float] = mapped_column(Float)

    patient: Mapped[Patient] = relationship(back_populates="limits_versions")
    channels: Mapped[list[ChannelLimitRow]] = relationship(order_by="ChannelLimitRow.channel")


# a channel's own joint-angle window (migration 0010): both ends or neither, min below max
CHANNEL_WINDOW_CHECK = (
    "(angle_min_rad IS NULL AND angle_max_rad IS NULL)"
    " OR (angle_min_rad IS NOT NULL AND angle_max_rad IS NOT NULL"
    " AND angle_min_rad < angle_max_rad)"
)


class ChannelLimitRow(Base):
    """Per-channel part of a limits version; a channel without a row may not stimulate.

    `angle_min_rad`/`angle_max_rad` (migration 0010): the joint-angle window of the joint this
    channel's muscle moves (in a multi-joint session joint j is held to its channel's window);
    both NULL: the version's window applies, as it did to every joint before 0010.

    `joint` (migration 0011): the joint this channel's muscle moves (fesapp.store.limits
    JOINT_NAMES), so its window is that joint's whatever order a session's joints are typed in
    (a session puts each joint on the channel naming it); NULL, as every row before 0011: the
    joint at the channel's place in the session (joint j on channel j + 1) or the single-joint
    elbow. At most one channel of a version names a joint (validated in fesapp.store.limits,
    as the version's other cross-channel rules).
    """

    __tablename__ = "channel_limits"
    __table_args__ = (
        CheckConstraint("channel >= 1 AND channel <= 8", name="channel"),
        CheckConstraint("max_current_ma >= 0 AND max_current_ma <= 130", name="current"),
        CheckConstraint(
            "max_pulse_width_us = 0 OR (max_pulse_width_us >= 20 AND max_pulse_width_us <= 500)",
            name="pulse_width",
        ),
        CheckConstraint(CHANNEL_WINDOW_CHECK, name="angle_window"),
        # migration 0011: a known joint, each on at most one channel of a version (NULLs are
        # distinct: any number of channels name none)
        CheckConstraint(f"joint IS NULL OR {_in('joint', JOINT_NAMES)}", name="joint"),
        UniqueConstraint("limits_id", "joint"),
    )

    limits_id: Mapped[int] = mapped_column(ForeignKey("limits_versions.id"), primary_key=True)
    channel: Mapped[int] = mapped_column(Integer, primary_key=True)
    max_current_ma: Mapped[float] = mapped_column(Float)
    max_pulse_width_us: Mapped[float] = mapped_column(Float)
    angle_min_rad: Mapped[float | None] = mapped_column(Float)
    angle_max_rad: Mapped[float | None] = mapped_column(Float)
    joint: Mapped[str | None] = mapped_column(String(16))


class TherapySession(Base):
    """One therapy session ("session" in the clinic; not a database session).

    `config` holds the full configuration as JSON: task, candidate grid, Q, dwell, modes,
    hardware. `limits_id` is the limits version the session ran under.
    """

    __tablename__ = "sessions"
    __table_args__ = (CheckConstraint(_in("status", SESSION_STATUSES), name="status"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"), index=True)
    therapist_id: Mapped[int] = mapped_column(ForeignKey("therapists.id"))
    limits_id: Mapped[int] = mapped_column(ForeignKey("limits_versions.id"))
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    ended_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    status: Mapped[str] = mapped_column(String(16))
    end_reason: Mapped[str | None] = mapped_column(Text)
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    # The process that runs the session (see fesapp.store.owner): a session still "running"
    # whose process is gone is marked interrupted; one of a live process is left alone.
    owner_host: Mapped[str | None] = mapped_column(String(255))
    owner_pid: Mapped[int | None] = mapped_column(Integer)
    owner_start: Mapped[str | None] = mapped_column(String(64))

    patient: Mapped[Patient] = relationship()
    therapist: Mapped[Therapist] = relationship()
    limits: Mapped[LimitsVersion] = relationship()
    candidates: Mapped[list[Candidate]] = relationship(order_by="Candidate.candidate_index")
    trials: Mapped[list[Trial]] = relationship(order_by="Trial.trial_index")
    events: Mapped[list[Event]] = relationship(order_by="Event.id")


class Candidate(Base):
    """One candidate model of a session's bank: zeta, omega [rad/s], k, T [samples].

    `joint_index` (migration 0009): in a multi-joint session, the joint whose bank the candidate
    belongs to (each joint's engine has its own bank; `candidate_index` stays session-wide).
    None in single-joint sessions.
    """

    __tablename__ = "candidates"

    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), primary_key=True)
    candidate_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    zeta: Mapped[float] = mapped_column(Float)
    omega: Mapped[float] = mapped_column(Float)
    k: Mapped[float] = mapped_column(Float)
    T: Mapped[int] = mapped_column(Integer)
    joint_index: Mapped[int | None] = mapped_column(Integer)


class Trial(Base):
    """One trial. Index 0 is the voluntary-only calibration trial.

    A 'complete' trial has every signal of SIGNAL_NAMES; an 'aborted' one has an `abort_reason`
    and the samples recorded up to the fault. `selected_candidate` is the candidate index whose
    controller computed this trial's input (None when no candidate was selected yet).
    """

    __tablename__ = "trials"
    __table_args__ = (
        UniqueConstraint("session_id", "trial_index"),
        CheckConstraint(_in("status", TRIAL_STATUSES), name="status"),
        CheckConstraint(
            "(status = 'complete' AND abort_reason IS NULL)"
            " OR (status = 'aborted' AND abort_reason IS NOT NULL)",
            name="abort_reason",
        ),
        CheckConstraint("trial_index >= 0 AND n_samples >= 0", name="counts"),
        CheckConstraint(
            "assistance IS NULL OR (assistance >= 0 AND assistance <= 1)", name="assistance"
        ),
        CheckConstraint("stim_effect IS NULL OR stim_effect > 0", name="stim_effect"),
        CheckConstraint(
            "(missing_samples IS NULL OR missing_samples >= 0)"
            " AND (missing_gap_ms IS NULL OR missing_gap_ms >= 0)",
            name="missing_samples",
        ),
        CheckConstraint(
            "(fitted_zeta IS NULL AND fitted_omega IS NULL AND fitted_k IS NULL"
            ' AND "fitted_T" IS NULL AND fitted_k_se IS NULL AND fitted_delay_ms IS NULL)'
            " OR (fitted_zeta IS NOT NULL AND fitted_omega > 0 AND fitted_k IS NOT NULL"
            ' AND "fitted_T" >= 1 AND (fitted_k_se IS NULL OR fitted_k_se >= 0)'
            " AND (fitted_delay_ms IS NULL OR fitted_delay_ms >= 0))",
            name="fitted_model",
        ),
        ForeignKeyConstraint(
            ["session_id", "selected_candidate"],
            ["candidates.session_id", "candidates.candidate_index"],
            name="fk_trials_selected_candidate_candidates",
        ),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"))
    trial_index: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16))
    abort_reason: Mapped[str | None] = mapped_column(Text)
    selected_candidate: Mapped[int | None] = mapped_column(Integer)
    switched: Mapped[bool] = mapped_column(Boolean, default=False)
    error_reference: Mapped[float | None] = mapped_column(Float)
    error_intent: Mapped[float | None] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    ended_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    # Clinical mode (migration 0005; None before it and in paper mode): the patient's own effort
    # k as shown to the therapist after this trial, its standard error, whether the data leave it
    # uncertain, and the session trial index whose data (with the later ones) still determine it.
    k_shown: Mapped[float | None] = mapped_column(Float)
    k_se: Mapped[float | None] = mapped_column(Float)
    k_uncertain: Mapped[bool | None] = mapped_column(Boolean)
    k_measured_trial: Mapped[int | None] = mapped_column(Integer)
    # A check trial runs a fraction `assistance` of the learned input so k stays measurable;
    # None = not recorded (the full learned input).
    check_trial: Mapped[bool | None] = mapped_column(Boolean)
    assistance: Mapped[float | None] = mapped_column(Float)
    # Migration 0006: the stimulation's effectiveness g the clinical fit found after this trial
    # (1: the calibrated map; lower: e.g. FES fatigue). None before a stimulated trial measured it.
    stim_effect: Mapped[float | None] = mapped_column(Float)
    # Migration 0007: the control deadlines the loop missed in this trial (a stall of the host:
    # its angle samples are NaN, never shifted) and the longest run of them [ms]. None before.
    missing_samples: Mapped[int | None] = mapped_column(Integer)
    missing_gap_ms: Mapped[float | None] = mapped_column(Float)
    # Migration 0008, clinical mode: the model the controller of the next trial is built on, as
    # the clinical fit found it after this trial (zeta, omega [rad/s], k and its standard error,
    # T [samples], the identified input delay [ms]); `selected_candidate` is only the bank's
    # candidate nearest to it. None in paper mode, without a fit, and before 0008.
    fitted_zeta: Mapped[float | None] = mapped_column(Float)
    fitted_omega: Mapped[float | None] = mapped_column(Float)
    fitted_k: Mapped[float | None] = mapped_column(Float)
    fitted_k_se: Mapped[float | None] = mapped_column(Float)
    fitted_T: Mapped[int | None] = mapped_column(Integer)
    fitted_delay_ms: Mapped[float | None] = mapped_column(Float)

    signals: Mapped[list[TrialSignal]] = relationship(order_by="TrialSignal.name")
    residual: Mapped[TrialResidual | None] = relationship()
    # migration 0009: one row per joint of a multi-joint trial; empty for single-joint ones
    joints: Mapped[list[TrialJoint]] = relationship(order_by="TrialJoint.joint_index")

    def signal(self, name: str) -> np.ndarray:
        """The decoded signal `name` (KeyError if this trial does not have it)."""
        for sig in self.signals:
            if sig.name == name:
                return sig.array()
        raise KeyError(f"trial {self.trial_index} has no signal {name!r}")


# the fitted model is whole or absent (its k error and delay may be unknown), as on trials
FITTED_MODEL_CHECK = (
    "(fitted_zeta IS NULL AND fitted_omega IS NULL AND fitted_k IS NULL"
    ' AND "fitted_T" IS NULL AND fitted_k_se IS NULL AND fitted_delay_ms IS NULL)'
    " OR (fitted_zeta IS NOT NULL AND fitted_omega > 0 AND fitted_k IS NOT NULL"
    ' AND "fitted_T" >= 1 AND (fitted_k_se IS NULL OR fitted_k_se >= 0)'
    " AND (fitted_delay_ms IS NULL OR fitted_delay_ms >= 0))"
)


class TrialJoint(Base):
    """One joint of a multi-joint trial (migration 0009): that joint's engine after the trial.

    `joint_index` is the column of the joint in the trial's (n, o) signals; `joint` its name
    ("shoulder"), `channel` the stimulation channel of its muscle, `sensor` what measured its
    angle. The errors are the 2-norms over this joint's samples [rad], as the trial's are over
    all of them; `selected_candidate` is a session-wide candidate index of this joint's bank;
    the k columns, `stim_effect` and the fitted model mean what they mean on `Trial`, for this
    joint's own clinical fit.
    """

    __tablename__ = "trial_joints"
    __table_args__ = (
        UniqueConstraint("trial_id", "joint"),
        CheckConstraint("joint_index >= 0", name="joint_index"),
        CheckConstraint("channel >= 1 AND channel <= 8", name="channel"),
        CheckConstraint("k_se IS NULL OR k_se >= 0", name="k_se"),
        CheckConstraint("stim_effect IS NULL OR stim_effect > 0", name="stim_effect"),
        CheckConstraint(FITTED_MODEL_CHECK, name="fitted_model"),
    )

    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    joint_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    joint: Mapped[str] = mapped_column(String(64))
    channel: Mapped[int] = mapped_column(Integer)
    muscle: Mapped[str | None] = mapped_column(String(64))
    sensor: Mapped[str | None] = mapped_column(String(32))
    error_reference: Mapped[float | None] = mapped_column(Float)
    error_intent: Mapped[float | None] = mapped_column(Float)
    selected_candidate: Mapped[int | None] = mapped_column(Integer)
    k_shown: Mapped[float | None] = mapped_column(Float)
    k_se: Mapped[float | None] = mapped_column(Float)
    k_uncertain: Mapped[bool | None] = mapped_column(Boolean)
    k_measured_trial: Mapped[int | None] = mapped_column(Integer)
    stim_effect: Mapped[float | None] = mapped_column(Float)
    fitted_zeta: Mapped[float | None] = mapped_column(Float)
    fitted_omega: Mapped[float | None] = mapped_column(Float)
    fitted_k: Mapped[float | None] = mapped_column(Float)
    fitted_k_se: Mapped[float | None] = mapped_column(Float)
    fitted_T: Mapped[int | None] = mapped_column(Integer)
    fitted_delay_ms: Mapped[float | None] = mapped_column(Float)


class _ArrayColumns:
    dtype: Mapped[str] = mapped_column(String(16))
    shape: Mapped[list[int]] = mapped_column(JSON)
    data: Mapped[bytes] = mapped_column(LargeBinary)

    def array(self) -> np.ndarray:
        """Decode to a read-only array (ArrayError if the bytes do not match dtype and shape)."""
        return decode_array(self.data, self.dtype, self.shape)


class TrialSignal(_ArrayColumns, Base):
    """One per-sample signal of a trial; axis 0 is time (length = trial.n_samples)."""

    __tablename__ = "trial_signals"
    __table_args__ = (
        CheckConstraint(_in("name", SIGNAL_NAMES + OPTIONAL_SIGNAL_NAMES), name="name"),
    )

    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    name: Mapped[str] = mapped_column(String(32), primary_key=True)


class TrialResidual(_ArrayColumns, Base):
    """The residual vector after a trial: one value per candidate of the bank."""

    __tablename__ = "trial_residuals"

    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"), primary_key=True)


class Event(Base):
    """A safety-relevant event: fault, e-stop, clipped limit... `detail` is free JSON.

    `trial_index` (not a foreign key) lets the session record an event before its trial is
    committed; `trial_time_s` is the time within that trial.
    """

    __tablename__ = "events"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    trial_index: Mapped[int | None] = mapped_column(Integer)
    at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    trial_time_s: Mapped[float | None] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(32))
    detail: Mapped[dict[str, Any]] = mapped_column(JSON)


class AuditEntry(Base):
    """Who changed which field of which record, when, from what to what (JSON-encoded values).

    `actor` is the username (or 'system:...' for command-line administration); `actor_id` the
    account if there is one. Password hashes are never written here (see accounts).
    """

    __tablename__ = "audit_log"
    __table_args__ = (Index("ix_audit_log_entity", "entity", "entity_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    actor: Mapped[str] = mapped_column(String(64))
    actor_id: Mapped[int | None] = mapped_column(ForeignKey("therapists.id"))
    entity: Mapped[str] = mapped_column(String(32))
    entity_id: Mapped[int | None] = mapped_column(Integer)
    field: Mapped[str] = mapped_column(String(64))
    old_value: Mapped[str | None] = mapped_column(Text)
    new_value: Mapped[str | None] = mapped_column(Text)


class TrialRating(Base):
    """The patient's comfort rating of one trial (0-10 NRS; None = skipped) and a short note.

    `trial_index` (as in `Event`) names a stored trial of the session; the repository checks it.
    Changed only through the repository, which audits every field.
    """

    __tablename__ = "trial_ratings"
    __table_args__ = (
        UniqueConstraint("session_id", "trial_index"),
        CheckConstraint("rating IS NULL OR (rating >= 0 AND rating <= 10)", name="rating"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    trial_index: Mapped[int] = mapped_column(Integer)
    rating: Mapped[int | None] = mapped_column(Integer)
    note: Mapped[str | None] = mapped_column(Text)
    rated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    rated_by_id: Mapped[int | None] = mapped_column(ForeignKey("therapists.id"))


class SessionRecord(Base):
    """The chart of one session: electrode placement, skin check before and after, notes.

    One row per session, created by the first form saved; every change is audited per field.
    `channel` is the stimulation channel the electrodes are on.
    """

    __tablename__ = "session_records"
    __table_args__ = (
        CheckConstraint(f"side IS NULL OR {_in('side', SIDES)}", name="side"),
        CheckConstraint(
            f"skin_before IS NULL OR {_in('skin_before', SKIN_STATES)}", name="skin_before"
        ),
        CheckConstraint(
            f"skin_after IS NULL OR {_in('skin_after', SKIN_STATES)}", name="skin_after"
        ),
        CheckConstraint("channel IS NULL OR (channel >= 1 AND channel <= 8)", name="channel"),
    )

    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), primary_key=True)
    channel: Mapped[int | None] = mapped_column(Integer)
    muscle: Mapped[str | None] = mapped_column(String(64))
    side: Mapped[str | None] = mapped_column(String(8))
    electrode_size: Mapped[str | None] = mapped_column(String(32))
    positions: Mapped[str | None] = mapped_column(Text)
    skin_before: Mapped[str | None] = mapped_column(String(16))
    skin_before_note: Mapped[str | None] = mapped_column(Text)
    skin_after: Mapped[str | None] = mapped_column(String(16))
    skin_after_note: Mapped[str | None] = mapped_column(Text)
    notes: Mapped[str | None] = mapped_column(Text)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)


class StoreMeta(Base):
    """Facts about the database itself, e.g. `kind` = 'demo' for the demo database of mock
    mode (the only database that may hold the public demo account)."""

    __tablename__ = "store_meta"

    key: Mapped[str] = mapped_column(String(32), primary_key=True)
    value: Mapped[str] = mapped_column(String(255))
