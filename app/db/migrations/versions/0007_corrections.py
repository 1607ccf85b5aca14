"""Corrections an operator makes, kept as history: removed sessions are marked, every change is logged.

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("sessions") as batch:
        batch.add_column(sa.Column("removed_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("removed_reason", sa.Text(), nullable=True))
    op.create_table(
        "changes",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("actuator_id", sa.Integer(), sa.ForeignKey("actuators.id"), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("kind", sa.String(40), nullable=False),
        sa.Column("target", sa.String(100), nullable=False),
        sa.Column("detail", sa.JSON(), nullable=False),
    )
    op.create_index("ix_changes_actuator_id", "changes", ["actuator_id"])


def downgrade() -> None:
    op.drop_table("changes")
    with op.batch_alter_table("sessions") as batch:
        batch.drop_column("removed_reason")
        batch.drop_column("removed_at")
