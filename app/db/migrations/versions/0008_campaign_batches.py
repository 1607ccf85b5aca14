"""A campaign's samples in rows of their own, one per post: a post writes what it adds, not the whole campaign.

Revision ID: 0008
Revises: 0007
"""

import json

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None

campaigns = sa.table("campaigns", sa.column("id", sa.Integer), sa.column("document", sa.JSON))
batches = sa.table(
    "campaign_batches",
    sa.column("campaign_id", sa.Integer),
    sa.column("seq", sa.Integer),
    sa.column("n_samples", sa.Integer),
    sa.column("samples", sa.JSON),
    sa.column("arrays", sa.LargeBinary),
)


def upgrade() -> None:
    op.create_table(
        "campaign_batches",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("campaign_id", sa.Integer(), sa.ForeignKey("campaigns.id"), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("samples", sa.JSON(), nullable=False),
        sa.Column("arrays", sa.LargeBinary(), nullable=True),
    )
    op.create_index("ix_campaign_batches_campaign_id", "campaign_batches", ["campaign_id"])
    op.create_index("ux_campaign_batches_seq", "campaign_batches", ["campaign_id", "seq"], unique=True)
    bind = op.get_bind()
    for campaign_id, document in bind.execute(sa.select(campaigns.c.id, campaigns.c.document)).all():
        document = json.loads(document) if isinstance(document, str) else dict(document)
        samples = document.pop("samples", [])
        document["n_samples"] = len(samples)
        if samples:  # parsed again when first read (the arrays need the actuator's geometry and checks)
            bind.execute(
                batches.insert().values(campaign_id=campaign_id, seq=0, n_samples=len(samples), samples=samples)
            )
        bind.execute(campaigns.update().where(campaigns.c.id == campaign_id).values(document=document))


def downgrade() -> None:
    bind = op.get_bind()
    for campaign_id, document in bind.execute(sa.select(campaigns.c.id, campaigns.c.document)).all():
        document = json.loads(document) if isinstance(document, str) else dict(document)
        rows = bind.execute(
            sa.select(batches.c.samples).where(batches.c.campaign_id == campaign_id).order_by(batches.c.seq)
        ).all()
        document["samples"] = [
            s for (samples,) in rows for s in (json.loads(samples) if isinstance(samples, str) else samples)
        ]
        document.pop("n_samples", None)
        bind.execute(campaigns.update().where(campaigns.c.id == campaign_id).values(document=document))
    op.drop_table("campaign_batches")
