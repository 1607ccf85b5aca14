"""A session's samples digest, unique per actuator: the same measurements are stored once.

Revision ID: 0006
Revises: 0005

Sessions stored before this revision keep a null digest (not compared).
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("sessions") as batch:
        batch.add_column(sa.Column("samples_sha256", sa.String(64), nullable=True))
    op.create_index("ux_sessions_actuator_samples", "sessions", ["actuator_id", "samples_sha256"], unique=True)


def downgrade() -> None:
    op.drop_index("ux_sessions_actuator_samples", table_name="sessions")
    with op.batch_alter_table("sessions") as batch:
        batch.drop_column("samples_sha256")
