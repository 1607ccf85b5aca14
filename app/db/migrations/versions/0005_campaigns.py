"""Live campaigns: plan, samples so far and last answer per campaign (docs/live-campaign.md).

Revision ID: 0005
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "campaigns",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("actuator_id", sa.Integer(), sa.ForeignKey("actuators.id"), nullable=False),
        sa.Column("status", sa.String(20), nullable=False),
        sa.Column("document", sa.JSON(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), sa.ForeignKey("sessions.id"), nullable=True),
        sa.Column("calibration_id", sa.Integer(), sa.ForeignKey("calibrations.id"), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_campaigns_actuator_id", "campaigns", ["actuator_id"])


def downgrade() -> None:
    op.drop_index("ix_campaigns_actuator_id", "campaigns")
    op.drop_table("campaigns")
