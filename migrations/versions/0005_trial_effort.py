"""The patient's own effort k per trial (clinical mode) and the assistance of check trials.

All nullable: trials stored before this revision, and paper-mode trials, have no k; a trial
without a recorded assistance ran with the full learned input.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-16 08:30:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = ("k_shown", "k_se", "k_uncertain", "k_measured_trial", "check_trial", "assistance")


def upgrade() -> None:
    # batch mode: SQLite cannot add a CHECK constraint to an existing table in place
    with op.batch_alter_table("trials", schema=None) as batch_op:
        batch_op.add_column(sa.Column("k_shown", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("k_se", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("k_uncertain", sa.Boolean(), nullable=True))
        batch_op.add_column(sa.Column("k_measured_trial", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("check_trial", sa.Boolean(), nullable=True))
        batch_op.add_column(sa.Column("assistance", sa.Float(), nullable=True))
        batch_op.create_check_constraint(
            "assistance", "assistance IS NULL OR (assistance >= 0 AND assistance <= 1)"
        )


def downgrade() -> None:
    with op.batch_alter_table("trials", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_trials_assistance"), type_="check")
        for name in reversed(COLUMNS):
            batch_op.drop_column(name)
