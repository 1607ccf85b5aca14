"""A calibration's key figures and drift, stored at completion, and a session's (frame, conditions, instrument,
name), stored at upload: lists never load result or session bodies. An actuator's required accuracy.

Revision ID: 0004
Revises: 0003
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.add_column(sa.Column("summary", sa.JSON(), nullable=True))
    with op.batch_alter_table("sessions") as batch:
        batch.add_column(sa.Column("summary", sa.JSON(), nullable=True))
    with op.batch_alter_table("actuators") as batch:
        batch.add_column(sa.Column("required_accuracy_mm", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.drop_column("summary")
    with op.batch_alter_table("sessions") as batch:
        batch.drop_column("summary")
    with op.batch_alter_table("actuators") as batch:
        batch.drop_column("required_accuracy_mm")
