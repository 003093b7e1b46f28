"""Session owner (host, pid, process start) to find sessions left running by a dead process;
`store_meta` to mark the demo database.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16 03:20:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("owner_host", sa.String(length=255), nullable=True))
        batch_op.add_column(sa.Column("owner_pid", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("owner_start", sa.String(length=64), nullable=True))
    op.create_table(
        "store_meta",
        sa.Column("key", sa.String(length=32), nullable=False),
        sa.Column("value", sa.String(length=255), nullable=False),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_store_meta")),
    )


def downgrade() -> None:
    op.drop_table("store_meta")
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.drop_column("owner_start")
        batch_op.drop_column("owner_pid")
        batch_op.drop_column("owner_host")
