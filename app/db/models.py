"""Storage models (SQLAlchemy 2). Schemas seen by clients live in :mod:`app.api.schemas.documents`."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Index, Integer, LargeBinary, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> datetime:
    """Timezone-aware now (UTC)."""
    return datetime.now(UTC)


class Base(DeclarativeBase):
    """Declarative base of all tables."""


class Actuator(Base):
    """A Stewart-platform actuator and its nominal geometry (mm)."""

    __tablename__ = "actuators"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    geometry: Mapped[dict] = mapped_column(JSON)
    priors: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    # defaults of condition-term calibrations: thermal_expansion_per_k, reference_conditions
    condition_defaults: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    # the command accuracy the telescope needs (mm): a line on the actuator page
    required_accuracy_mm: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class MeasurementSession(Base):
    """One measurement campaign: the body exactly as uploaded, and its parsed form."""

    __tablename__ = "sessions"
    # the same measurements are stored once per actuator (the index decides a race between two processes)
    __table_args__ = (Index("ux_sessions_actuator_samples", "actuator_id", "samples_sha256", unique=True),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    actuator_id: Mapped[int] = mapped_column(ForeignKey("actuators.id"), index=True)
    actuator: Mapped[Actuator] = relationship(lazy="select")
    content_type: Mapped[str] = mapped_column(String(100))
    raw: Mapped[str] = mapped_column(Text)
    document: Mapped[dict] = mapped_column(JSON)
    n_samples: Mapped[int] = mapped_column(Integer)
    # frame, conditions range, instrument and name, from the document at upload (app.services.summary.session_summary)
    summary: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    # SHA-256 of the parsed samples (app.db.crud.samples_digest); null for sessions stored before it existed
    samples_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    # removed by an operator (DELETE /v1/sessions/{id}) but kept, because a calibration used it
    removed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    removed_reason: Mapped[str | None] = mapped_column(Text, nullable=True)


class CalibrationJob(Base):
    """A calibration job and, once done, its result or error."""

    __tablename__ = "calibrations"
    __table_args__ = (Index("ix_calibrations_status_id", "status", "id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    # several sessions calibrated together (session_id is the first); None for one
    session_ids: Mapped[list | None] = mapped_column(JSON, nullable=True)
    actuator_id: Mapped[int] = mapped_column(ForeignKey("actuators.id"), index=True)
    status: Mapped[str] = mapped_column(String(20), default="queued")
    options: Mapped[dict] = mapped_column(JSON, default=dict)
    result: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    # key figures and drift against the previous comparable calibration (app.services.summary), set at completion
    summary: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    error: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker_id: Mapped[str | None] = mapped_column(String(200), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    solve_seconds: Mapped[float | None] = mapped_column(Float, nullable=True)


class Campaign(Base):
    """A live campaign (docs/live-campaign.md): its plan, how many samples were measured, the last answer.

    The samples live in :class:`CampaignBatch` rows, one per post, so that a post writes what it adds and never
    the samples stored before it. ``version`` grows with every stored measurement: a write that finds another
    version lost a race and is retried, so that concurrent posts to one campaign are serialised.
    """

    __tablename__ = "campaigns"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    actuator_id: Mapped[int] = mapped_column(ForeignKey("actuators.id"), index=True)
    actuator: Mapped[Actuator] = relationship(lazy="select")
    status: Mapped[str] = mapped_column(String(20), default="measuring")  # measuring, done, finished
    document: Mapped[dict] = mapped_column(JSON)
    version: Mapped[int] = mapped_column(Integer, default=0)
    session_id: Mapped[int | None] = mapped_column(ForeignKey("sessions.id"), nullable=True)
    calibration_id: Mapped[int | None] = mapped_column(ForeignKey("calibrations.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class CampaignBatch(Base):
    """The samples of one post to a campaign: as posted (JSON, mm and deg) and parsed (``arrays``: float64 rows of
    ``[6 legs mm, x y z mm, roll pitch yaw rad, elevation deg, temperature C]``, NaN where no conditions; null for
    batches moved from documents stored before this table, parsed again when read)."""

    __tablename__ = "campaign_batches"
    __table_args__ = (Index("ux_campaign_batches_seq", "campaign_id", "seq", unique=True),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id"), index=True)
    seq: Mapped[int] = mapped_column(Integer)  # the campaign's version this post made
    n_samples: Mapped[int] = mapped_column(Integer)
    samples: Mapped[list] = mapped_column(JSON)
    arrays: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)


class Collimation(Base):
    """A collimation model fitted to wavefront-sensor data (docs/collimation.md): the body as uploaded, the parsed
    rows, the model, and its key figures (``summary``: rows, outliers, axes and terms, adequacy) for lists."""

    __tablename__ = "collimations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    actuator_id: Mapped[int] = mapped_column(ForeignKey("actuators.id"), index=True)
    content_type: Mapped[str] = mapped_column(String(100))
    raw: Mapped[str] = mapped_column(Text)
    data: Mapped[dict] = mapped_column(JSON)
    model: Mapped[dict] = mapped_column(JSON)
    summary: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Change(Base):
    """A correction an operator made (an actuator's fields, a session removed, a job cancelled): the history."""

    __tablename__ = "changes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    actuator_id: Mapped[int] = mapped_column(ForeignKey("actuators.id"), index=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    kind: Mapped[str] = mapped_column(String(40))  # "actuator updated", "session removed", "calibration cancelled"
    target: Mapped[str] = mapped_column(String(100))  # "actuator 3", "session 12", "calibration 40"
    detail: Mapped[dict] = mapped_column(JSON)  # per field [before, after]; the reason
