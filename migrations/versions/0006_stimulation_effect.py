"""The stimulation's effectiveness g per trial (clinical mode): how much muscle input one unit of
the calibrated stimulation map delivered, as the fit found it after the trial (1: as calibrated;
it falls with FES fatigue). Nullable: older trials, paper-mode trials and trials before the first
stimulated one have none.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-16 12:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # batch mode: SQLite cannot add a CHECK constraint to an existing table in place
    with op.batch_alter_table("trials", schema=None) as batch_op:
        batch_op.add_column(sa.Column("stim_effect", sa.Float(), nullable=True))
        batch_op.create_check_constraint("stim_effect", "stim_effect IS NULL OR stim_effect > 0")


def downgrade() -> None:
    with op.batch_alter_table("trials", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_trials_stim_effect"), type_="check")
        batch_op.drop_column("stim_effect")
