"""Channel joints: each channel row of a limits version may name the joint its muscle moves
(`joint`: shoulder, elbow or wrist; at most one channel of a version per joint), so the
channel's joint-angle window (0010) is that joint's. Before 0011 a multi-joint session put joint
j on channel j + 1 in the order the therapist typed, so a window written for the elbow could
hold the wrist (`--joints elbow,wrist` held the wrist to channel 2's window); a session now puts
each joint on the channel naming it. NULL, as every row stored before 0011: the joint at the
channel's place in the session, as before. Limits versions stay immutable: a name is a new
version.

Revision ID: 0011
Revises: 0010
Create Date: 2027-02-10 10:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# the model's rule (fesapp.store.models.ChannelLimitRow, JOINT_NAMES), as written for 0011
CHECK = "joint IS NULL OR joint IN ('shoulder', 'elbow', 'wrist')"


def upgrade() -> None:
    # batch mode: SQLite cannot add a CHECK or UNIQUE constraint to an existing table in place
    with op.batch_alter_table("channel_limits", schema=None) as batch_op:
        batch_op.add_column(sa.Column("joint", sa.String(length=16), nullable=True))
        batch_op.create_check_constraint("joint", CHECK)
        batch_op.create_unique_constraint(
            batch_op.f("uq_channel_limits_limits_id_joint"), ["limits_id", "joint"]
        )


def downgrade() -> None:
    # the windows stay on their channels; which joint each is for is lost (a 0010 fesapp puts
    # joint j on channel j + 1 again: check the order of --joints against the windows)
    with op.batch_alter_table("channel_limits", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("uq_channel_limits_limits_id_joint"), type_="unique")
        batch_op.drop_constraint(batch_op.f("ck_channel_limits_joint"), type_="check")
        batch_op.drop_column("joint")
