"""Collimation models fitted to wavefront-sensor data, stored per actuator beside its calibrations.

Revision ID: 0009
Revises: 0008
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "collimations",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("actuator_id", sa.Integer(), sa.ForeignKey("actuators.id"), nullable=False),
        sa.Column("content_type", sa.String(100), nullable=False),
        sa.Column("raw", sa.Text(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.Column("model", sa.JSON(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_collimations_actuator_id", "collimations", ["actuator_id"])


def downgrade() -> None:
    op.drop_table("collimations")
