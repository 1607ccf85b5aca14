"""Calibrations of several sessions: the stored session ids (the first is ``session_id``); an
actuator's defaults for condition terms (expansion coefficient, reference conditions).

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.add_column(sa.Column("session_ids", sa.JSON(), nullable=True))
    with op.batch_alter_table("actuators") as batch:
        batch.add_column(sa.Column("condition_defaults", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.drop_column("session_ids")
    with op.batch_alter_table("actuators") as batch:
        batch.drop_column("condition_defaults")
