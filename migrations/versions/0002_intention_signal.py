"""Trial signal `intention`: the intended movement, where it is known (simulated patients).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 00:10:00
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD = (
    "time_s",
    "reference",
    "angle",
    "applied_input",
    "pulse_width_us",
    "current_ma",
    "voluntary_effort",
)
NEW = (*OLD, "intention")


def _names(values: tuple[str, ...]) -> str:
    return f"name IN ({', '.join(repr(v) for v in values)})"


def upgrade() -> None:
    # batch mode: SQLite cannot alter a CHECK constraint in place, so the table is copied
    with op.batch_alter_table("trial_signals", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_trial_signals_name"), type_="check")
        batch_op.create_check_constraint("name", _names(NEW))


def downgrade() -> None:
    op.execute("DELETE FROM trial_signals WHERE name = 'intention'")
    with op.batch_alter_table("trial_signals", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_trial_signals_name"), type_="check")
        batch_op.create_check_constraint("name", _names(OLD))
