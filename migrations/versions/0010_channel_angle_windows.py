"""Per-joint angle windows: each channel row of a limits version may carry the joint-angle
window of the joint that channel's muscle moves (`angle_min_rad`, `angle_max_rad`, both or
neither, the minimum below the maximum). NULL, as every row stored before 0010: the version's
own window applies, as it did to every joint. Limits versions stay immutable: a new window is a
new version.

Revision ID: 0010
Revises: 0009
Create Date: 2027-02-03 10:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# the model's rule (fesapp.store.models.CHANNEL_WINDOW_CHECK), as it was written for 0010
CHECK = (
    "(angle_min_rad IS NULL AND angle_max_rad IS NULL)"
    " OR (angle_min_rad IS NOT NULL AND angle_max_rad IS NOT NULL"
    " AND angle_min_rad < angle_max_rad)"
)


def upgrade() -> None:
    # batch mode: SQLite cannot add a CHECK constraint to an existing table in place
    with op.batch_alter_table("channel_limits", schema=None) as batch_op:
        batch_op.add_column(sa.Column("angle_min_rad", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("angle_max_rad", sa.Float(), nullable=True))
        batch_op.create_check_constraint("angle_window", CHECK)


def downgrade() -> None:
    # the versions keep their own window; a channel's window is lost (a 0009 fesapp held every
    # joint to the version's window)
    with op.batch_alter_table("channel_limits", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_channel_limits_angle_window"), type_="check")
        batch_op.drop_column("angle_max_rad")
        batch_op.drop_column("angle_min_rad")
