"""Initial schema: accounts, patients, versioned limits, sessions, trials, events, audit.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-13 22:43:24.554770
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "patients",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("code", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_patients")),
        sa.UniqueConstraint("code", name=op.f("uq_patients_code")),
    )
    op.create_table(
        "therapists",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column("failed_logins", sa.Integer(), nullable=False),
        sa.Column("locked_until", sa.DateTime(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint("role IN ('therapist', 'admin')", name=op.f("ck_therapists_role")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_therapists")),
        sa.UniqueConstraint("username", name=op.f("uq_therapists_username")),
    )
    op.create_table(
        "audit_log",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("actor", sa.String(length=64), nullable=False),
        sa.Column("actor_id", sa.Integer(), nullable=True),
        sa.Column("entity", sa.String(length=32), nullable=False),
        sa.Column("entity_id", sa.Integer(), nullable=True),
        sa.Column("field", sa.String(length=64), nullable=False),
        sa.Column("old_value", sa.Text(), nullable=True),
        sa.Column("new_value", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(
            ["actor_id"], ["therapists.id"], name=op.f("fk_audit_log_actor_id_therapists")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit_log")),
    )
    with op.batch_alter_table("audit_log", schema=None) as batch_op:
        batch_op.create_index("ix_audit_log_entity", ["entity", "entity_id"], unique=False)

    op.create_table(
        "limits_versions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("max_frequency_hz", sa.Float(), nullable=False),
        sa.Column("max_pulse_width_step_us", sa.Float(), nullable=False),
        sa.Column("angle_min_rad", sa.Float(), nullable=False),
        sa.Column("angle_max_rad", sa.Float(), nullable=False),
        sa.Column("max_trial_s", sa.Float(), nullable=False),
        sa.Column("max_session_s", sa.Float(), nullable=False),
        sa.CheckConstraint(
            "angle_min_rad < angle_max_rad", name=op.f("ck_limits_versions_angle_window")
        ),
        sa.CheckConstraint(
            "max_frequency_hz >= 1 AND max_frequency_hz <= 50",
            name=op.f("ck_limits_versions_frequency"),
        ),
        sa.CheckConstraint(
            "max_pulse_width_step_us > 0 AND max_pulse_width_step_us <= 500",
            name=op.f("ck_limits_versions_ramp"),
        ),
        sa.CheckConstraint(
            "max_trial_s > 0 AND max_session_s >= max_trial_s",
            name=op.f("ck_limits_versions_durations"),
        ),
        sa.ForeignKeyConstraint(
            ["created_by_id"],
            ["therapists.id"],
            name=op.f("fk_limits_versions_created_by_id_therapists"),
        ),
        sa.ForeignKeyConstraint(
            ["patient_id"], ["patients.id"], name=op.f("fk_limits_versions_patient_id_patients")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_limits_versions")),
        sa.UniqueConstraint(
            "patient_id", "version", name=op.f("uq_limits_versions_patient_id_version")
        ),
    )
    op.create_table(
        "patient_identities",
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("full_name", sa.String(length=200), nullable=True),
        sa.Column("date_of_birth", sa.Date(), nullable=True),
        sa.ForeignKeyConstraint(
            ["patient_id"], ["patients.id"], name=op.f("fk_patient_identities_patient_id_patients")
        ),
        sa.PrimaryKeyConstraint("patient_id", name=op.f("pk_patient_identities")),
    )
    op.create_table(
        "channel_limits",
        sa.Column("limits_id", sa.Integer(), nullable=False),
        sa.Column("channel", sa.Integer(), nullable=False),
        sa.Column("max_current_ma", sa.Float(), nullable=False),
        sa.Column("max_pulse_width_us", sa.Float(), nullable=False),
        sa.CheckConstraint("channel >= 1 AND channel <= 8", name=op.f("ck_channel_limits_channel")),
        sa.CheckConstraint(
            "max_current_ma >= 0 AND max_current_ma <= 130", name=op.f("ck_channel_limits_current")
        ),
        sa.CheckConstraint(
            "max_pulse_width_us = 0 OR (max_pulse_width_us >= 20 AND max_pulse_width_us <= 500)",
            name=op.f("ck_channel_limits_pulse_width"),
        ),
        sa.ForeignKeyConstraint(
            ["limits_id"],
            ["limits_versions.id"],
            name=op.f("fk_channel_limits_limits_id_limits_versions"),
        ),
        sa.PrimaryKeyConstraint("limits_id", "channel", name=op.f("pk_channel_limits")),
    )
    op.create_table(
        "sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("therapist_id", sa.Integer(), nullable=False),
        sa.Column("limits_id", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("ended_at", sa.DateTime(), nullable=True),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("end_reason", sa.Text(), nullable=True),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.CheckConstraint(
            "status IN ('running', 'completed', 'aborted', 'interrupted')",
            name=op.f("ck_sessions_status"),
        ),
        sa.ForeignKeyConstraint(
            ["limits_id"],
            ["limits_versions.id"],
            name=op.f("fk_sessions_limits_id_limits_versions"),
        ),
        sa.ForeignKeyConstraint(
            ["patient_id"], ["patients.id"], name=op.f("fk_sessions_patient_id_patients")
        ),
        sa.ForeignKeyConstraint(
            ["therapist_id"], ["therapists.id"], name=op.f("fk_sessions_therapist_id_therapists")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_sessions")),
    )
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_sessions_patient_id"), ["patient_id"], unique=False)

    op.create_table(
        "candidates",
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("candidate_index", sa.Integer(), nullable=False),
        sa.Column("zeta", sa.Float(), nullable=False),
        sa.Column("omega", sa.Float(), nullable=False),
        sa.Column("k", sa.Float(), nullable=False),
        sa.Column("T", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_candidates_session_id_sessions")
        ),
        sa.PrimaryKeyConstraint("session_id", "candidate_index", name=op.f("pk_candidates")),
    )
    op.create_table(
        "events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("trial_index", sa.Integer(), nullable=True),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("trial_time_s", sa.Float(), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_events_session_id_sessions")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_events")),
    )
    with op.batch_alter_table("events", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_events_session_id"), ["session_id"], unique=False)

    op.create_table(
        "trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("trial_index", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("abort_reason", sa.Text(), nullable=True),
        sa.Column("selected_candidate", sa.Integer(), nullable=True),
        sa.Column("switched", sa.Boolean(), nullable=False),
        sa.Column("error_reference", sa.Float(), nullable=True),
        sa.Column("error_intent", sa.Float(), nullable=True),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("ended_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint(
            "(status = 'complete' AND abort_reason IS NULL)"
            " OR (status = 'aborted' AND abort_reason IS NOT NULL)",
            name=op.f("ck_trials_abort_reason"),
        ),
        sa.CheckConstraint("status IN ('complete', 'aborted')", name=op.f("ck_trials_status")),
        sa.CheckConstraint("trial_index >= 0 AND n_samples >= 0", name=op.f("ck_trials_counts")),
        sa.ForeignKeyConstraint(
            ["session_id", "selected_candidate"],
            ["candidates.session_id", "candidates.candidate_index"],
            name="fk_trials_selected_candidate_candidates",
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_trials_session_id_sessions")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trials")),
        sa.UniqueConstraint(
            "session_id", "trial_index", name=op.f("uq_trials_session_id_trial_index")
        ),
    )
    op.create_table(
        "trial_residuals",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("dtype", sa.String(length=16), nullable=False),
        sa.Column("shape", sa.JSON(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trials.id"], name=op.f("fk_trial_residuals_trial_id_trials")
        ),
        sa.PrimaryKeyConstraint("trial_id", name=op.f("pk_trial_residuals")),
    )
    op.create_table(
        "trial_signals",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=32), nullable=False),
        sa.Column("dtype", sa.String(length=16), nullable=False),
        sa.Column("shape", sa.JSON(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.CheckConstraint(
            "name IN ('time_s', 'reference', 'angle', 'applied_input', 'pulse_width_us',"
            " 'current_ma', 'voluntary_effort')",
            name=op.f("ck_trial_signals_name"),
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trials.id"], name=op.f("fk_trial_signals_trial_id_trials")
        ),
        sa.PrimaryKeyConstraint("trial_id", "name", name=op.f("pk_trial_signals")),
    )


def downgrade() -> None:
    op.drop_table("trial_signals")
    op.drop_table("trial_residuals")
    op.drop_table("trials")
    with op.batch_alter_table("events", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_events_session_id"))

    op.drop_table("events")
    op.drop_table("candidates")
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_sessions_patient_id"))

    op.drop_table("sessions")
    op.drop_table("channel_limits")
    op.drop_table("patient_identities")
    op.drop_table("limits_versions")
    with op.batch_alter_table("audit_log", schema=None) as batch_op:
        batch_op.drop_index("ix_audit_log_entity")

    op.drop_table("audit_log")
    op.drop_table("therapists")
    op.drop_table("patients")
