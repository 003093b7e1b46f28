"""Clinical record: per-trial comfort ratings, per-session chart, comfort limit, archive.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16 03:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


SIDES = ("left", "right")
SKIN_STATES = ("intact", "redness", "irritation", "lesion")


def upgrade() -> None:
    # batch mode: SQLite cannot add a CHECK constraint to an existing table in place
    with op.batch_alter_table("patients", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("comfort_limit", sa.Integer(), nullable=False, server_default="7")
        )
        batch_op.add_column(sa.Column("archived_at", sa.DateTime(), nullable=True))
        batch_op.create_check_constraint(
            "comfort_limit", "comfort_limit >= 0 AND comfort_limit <= 10"
        )
    op.create_table(
        "trial_ratings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("trial_index", sa.Integer(), nullable=False),
        sa.Column("rating", sa.Integer(), nullable=True),
        sa.Column("note", sa.Text(), nullable=True),
        sa.Column("rated_at", sa.DateTime(), nullable=False),
        sa.Column("rated_by_id", sa.Integer(), nullable=True),
        sa.CheckConstraint(
            "rating IS NULL OR (rating >= 0 AND rating <= 10)", name=op.f("ck_trial_ratings_rating")
        ),
        sa.ForeignKeyConstraint(
            ["rated_by_id"], ["therapists.id"], name=op.f("fk_trial_ratings_rated_by_id_therapists")
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_trial_ratings_session_id_sessions")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trial_ratings")),
        sa.UniqueConstraint(
            "session_id", "trial_index", name=op.f("uq_trial_ratings_session_id_trial_index")
        ),
    )
    with op.batch_alter_table("trial_ratings", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_trial_ratings_session_id"), ["session_id"], unique=False
        )
    op.create_table(
        "session_records",
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("channel", sa.Integer(), nullable=True),
        sa.Column("muscle", sa.String(length=64), nullable=True),
        sa.Column("side", sa.String(length=8), nullable=True),
        sa.Column("electrode_size", sa.String(length=32), nullable=True),
        sa.Column("positions", sa.Text(), nullable=True),
        sa.Column("skin_before", sa.String(length=16), nullable=True),
        sa.Column("skin_before_note", sa.Text(), nullable=True),
        sa.Column("skin_after", sa.String(length=16), nullable=True),
        sa.Column("skin_after_note", sa.Text(), nullable=True),
        sa.Column("notes", sa.Text(), nullable=True),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint(
            f"side IS NULL OR {_in('side', SIDES)}", name=op.f("ck_session_records_side")
        ),
        sa.CheckConstraint(
            f"skin_before IS NULL OR {_in('skin_before', SKIN_STATES)}",
            name=op.f("ck_session_records_skin_before"),
        ),
        sa.CheckConstraint(
            f"skin_after IS NULL OR {_in('skin_after', SKIN_STATES)}",
            name=op.f("ck_session_records_skin_after"),
        ),
        sa.CheckConstraint(
            "channel IS NULL OR (channel >= 1 AND channel <= 8)",
            name=op.f("ck_session_records_channel"),
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_session_records_session_id_sessions")
        ),
        sa.PrimaryKeyConstraint("session_id", name=op.f("pk_session_records")),
    )


def downgrade() -> None:
    op.drop_table("session_records")
    with op.batch_alter_table("trial_ratings", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_trial_ratings_session_id"))
    op.drop_table("trial_ratings")
    with op.batch_alter_table("patients", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_patients_comfort_limit"), type_="check")
        batch_op.drop_column("archived_at")
        batch_op.drop_column("comfort_limit")
