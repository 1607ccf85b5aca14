"""Database queries of the REST service (one place, no query in a route).

Every function takes a SQLAlchemy session and returns ORM rows or plain values;
lists are bounded, ordered and fetched in a fixed number of queries (no N+1).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import Text, cast, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer

from app.db.models import Actuator, CalibrationJob, Campaign, CampaignBatch, MeasurementSession, utcnow


class NameTaken(Exception):
    """An actuator with this name exists."""


def create_actuator(
    db: Session,
    name: str,
    geometry: dict[str, Any],
    priors: dict | None = None,
    condition_defaults: dict | None = None,
    required_accuracy_mm: float | None = None,
) -> Actuator:
    """Store a new actuator (committed); raises NameTaken for a duplicate name."""
    actuator = Actuator(
        name=name,
        geometry=geometry,
        priors=priors,
        condition_defaults=condition_defaults,
        required_accuracy_mm=required_accuracy_mm,
    )
    db.add(actuator)
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise NameTaken(name) from None
    return actuator


def get_actuator(db: Session, actuator_id: int) -> Actuator | None:
    """The actuator with this id, or None."""
    return db.get(Actuator, actuator_id)


def list_actuators(db: Session, limit: int = 100, offset: int = 0) -> list[Actuator]:
    """Actuators, oldest first."""
    return list(db.scalars(select(Actuator).order_by(Actuator.id).limit(limit).offset(offset)))


def actuator_overview(db: Session) -> list[tuple[Actuator, int, CalibrationJob | None]]:
    """Every actuator with its session count and latest calibration, in three queries."""
    actuators = list(db.scalars(select(Actuator).order_by(Actuator.id)))
    kept = MeasurementSession.removed_at.is_(None)
    counts = dict(
        db.execute(
            select(MeasurementSession.actuator_id, func.count()).where(kept).group_by(MeasurementSession.actuator_id)
        ).all()
    )
    latest_ids = select(func.max(CalibrationJob.id)).group_by(CalibrationJob.actuator_id)
    jobs = select(CalibrationJob).options(defer(CalibrationJob.result)).where(CalibrationJob.id.in_(latest_ids))
    latest = {job.actuator_id: job for job in db.scalars(jobs)}  # the summary, not the result body
    return [(a, int(counts.get(a.id, 0)), latest.get(a.id)) for a in actuators]


class DuplicateSession(Exception):
    """The actuator has a stored session with the same samples: ``existing`` is its id."""

    def __init__(self, existing: int | None) -> None:
        super().__init__(existing)
        self.existing = existing


def samples_digest(document: dict[str, Any]) -> str:
    """SHA-256 (hex) of a parsed session document's ``frame`` and ``samples`` (legs, poses, conditions: mm, deg),
    canonical JSON in any order: the same measurements give the same digest whatever the upload's format, order,
    noise or metadata."""
    import hashlib
    import json

    canonical = sorted(json.dumps(sample, sort_keys=True, separators=(",", ":")) for sample in document["samples"])
    content = json.dumps([document.get("frame", "base"), canonical], separators=(",", ":"))
    return hashlib.sha256(content.encode()).hexdigest()


def create_session(
    db: Session,
    actuator_id: int,
    content_type: str,
    raw: str,
    document: dict[str, Any] | str,
    n_samples: int,
    summary: dict[str, Any] | None = None,
    commit: bool = True,
    digest: str | None = None,
) -> MeasurementSession:
    """Store a parsed session with its body as uploaded and its summary (committed unless ``commit`` is False:
    then flushed, its id known, within the caller's transaction). ``document`` is the parsed Session document,
    or its text (:class:`app.core.formats.JSONText`, stored as it is) with its :func:`samples_digest` given.

    Raises:
        DuplicateSession: naming the stored session of this actuator with the same samples (nothing stored; the
            transaction rolled back). The unique index decides a race between two processes.
    """
    digest = digest or samples_digest(document)
    existing = _session_with_digest(db, actuator_id, digest)
    if existing is not None:
        raise DuplicateSession(existing)
    stored = MeasurementSession(
        actuator_id=actuator_id,
        content_type=content_type,
        raw=raw,
        document=document,
        n_samples=n_samples,
        summary=summary,
        samples_sha256=digest,
    )
    db.add(stored)
    try:
        if commit:
            db.commit()
        else:
            db.flush()
    except IntegrityError:  # another process stored the same samples between the check and the insert
        db.rollback()
        raise DuplicateSession(_session_with_digest(db, actuator_id, digest)) from None
    return stored


def _session_with_digest(db: Session, actuator_id: int, digest: str) -> int | None:
    """The id of the actuator's stored session with this samples digest, or None."""
    return db.scalar(
        select(MeasurementSession.id).where(
            MeasurementSession.actuator_id == actuator_id, MeasurementSession.samples_sha256 == digest
        )
    )


def get_session(db: Session, session_id: int) -> MeasurementSession | None:
    """The stored session with this id, or None; its body and document are not read (:func:`session_text`)."""
    return db.get(
        MeasurementSession, session_id, options=[defer(MeasurementSession.raw), defer(MeasurementSession.document)]
    )


def session_text(db: Session, session_id: int) -> str | None:
    """The stored session's parsed document as JSON text, never parsed here (a solver or pool process parses it,
    or an answer carries it as it is): one long JSON call would hold the API process's GIL."""
    return db.scalar(select(cast(MeasurementSession.document, Text)).where(MeasurementSession.id == session_id))


def session_metadata(db: Session, session_id: int) -> dict[str, Any]:
    """The stored session document's ``metadata`` (the database extracts it; the document is not read here)."""
    value = db.scalar(select(MeasurementSession.document["metadata"]).where(MeasurementSession.id == session_id))
    return value if isinstance(value, dict) else {}


def list_sessions(db: Session, actuator_id: int, limit: int | None = None, offset: int = 0) -> list[MeasurementSession]:
    """An actuator's sessions, newest first (bodies not loaded: the raw upload and the document are deferred)."""
    return list(
        db.scalars(
            select(MeasurementSession)
            .options(defer(MeasurementSession.raw), defer(MeasurementSession.document))
            .where(MeasurementSession.actuator_id == actuator_id, MeasurementSession.removed_at.is_(None))
            .order_by(MeasurementSession.id.desc())
            .limit(limit)
            .offset(offset)
        )
    )


def count_rows(db: Session, model, actuator_id: int) -> int:
    """How many sessions (not removed) or calibrations (``model``) an actuator has."""
    query = select(func.count()).select_from(model).where(model.actuator_id == actuator_id)
    if model is MeasurementSession:
        query = query.where(MeasurementSession.removed_at.is_(None))
    return int(db.scalar(query) or 0)


def get_calibration(db: Session, calibration_id: int, with_result: bool = True) -> CalibrationJob | None:
    """The calibration job with this id, or None; ``with_result`` False: its Result not read (:func:`result_text`)."""
    return db.get(CalibrationJob, calibration_id, options=[] if with_result else [defer(CalibrationJob.result)])


def result_text(db: Session, calibration_id: int) -> str | None:
    """The calibration's stored Result as JSON text (None before it has one), never parsed here."""
    return db.scalar(select(cast(CalibrationJob.result, Text)).where(CalibrationJob.id == calibration_id))


def list_calibrations(db: Session, actuator_id: int, limit: int | None = None, offset: int = 0) -> list[CalibrationJob]:
    """An actuator's calibrations, newest first (result bodies deferred: read ``summary``)."""
    return list(
        db.scalars(
            select(CalibrationJob)
            .options(defer(CalibrationJob.result))
            .where(CalibrationJob.actuator_id == actuator_id)
            .order_by(CalibrationJob.id.desc())
            .limit(limit)
            .offset(offset)
        )
    )


def succeeded_calibrations(db: Session, actuator_id: int) -> list[CalibrationJob]:
    """An actuator's succeeded calibrations, newest first (result bodies deferred)."""
    return list(
        db.scalars(
            select(CalibrationJob)
            .options(defer(CalibrationJob.result))
            .where(CalibrationJob.actuator_id == actuator_id, CalibrationJob.status == "succeeded")
            .order_by(CalibrationJob.id.desc())
        )
    )


def earlier_summaries(db: Session, job: CalibrationJob) -> list[CalibrationJob]:
    """Succeeded calibrations of ``job``'s actuator before it, of other sessions, newest first (no bodies)."""
    return list(db.scalars(_earlier_of_other_sessions(job).options(defer(CalibrationJob.result))))


def _earlier_of_other_sessions(job: CalibrationJob):
    """The query of the succeeded calibrations of ``job``'s actuator before it, of other sessions, newest first."""
    return (
        select(CalibrationJob)
        .where(
            CalibrationJob.actuator_id == job.actuator_id,
            CalibrationJob.status == "succeeded",
            CalibrationJob.id < job.id,
            CalibrationJob.session_id != job.session_id,
        )
        .order_by(CalibrationJob.id.desc())
    )


def load_result(db: Session, job_id: int) -> dict[str, Any] | None:
    """One calibration's result body."""
    return db.scalar(select(CalibrationJob.result).where(CalibrationJob.id == job_id))


def previous_succeeded(db: Session, job: CalibrationJob) -> CalibrationJob | None:
    """The newest succeeded calibration of the same actuator before ``job`` from another session, or None.

    Another session: a re-run of the same measurements with other options is not a drift baseline.
    """
    return db.scalar(_earlier_of_other_sessions(job).options(defer(CalibrationJob.result)).limit(1))


def store_result(db: Session, job: CalibrationJob, result: dict[str, Any], summary: dict[str, Any]) -> CalibrationJob:
    """Replace a job's stored result and summary (a validation added to it), committed; the drift is kept."""
    job.result = result
    job.summary = {**summary, "drift": (job.summary or {}).get("drift")}
    db.commit()
    return job


class CampaignConflict(Exception):
    """Another request stored a measurement of this campaign first."""


def create_campaign(db: Session, actuator_id: int, document: dict[str, Any]) -> Campaign:
    """Store a new live campaign (committed)."""
    campaign = Campaign(actuator_id=actuator_id, status="measuring", document=document, version=0)
    db.add(campaign)
    db.commit()
    return campaign


def get_campaign(db: Session, campaign_id: int) -> Campaign | None:
    """The campaign with this id, or None (always read afresh: another request may have stored since)."""
    return db.get(Campaign, campaign_id, populate_existing=True)


def list_campaigns(db: Session, actuator_id: int, limit: int = 100) -> list[Campaign]:
    """An actuator's campaigns, newest first."""
    query = select(Campaign).where(Campaign.actuator_id == actuator_id).order_by(Campaign.id.desc()).limit(limit)
    return list(db.scalars(query))


def claim_campaign_finish(db: Session, campaign: Campaign, version: int) -> None:
    """Mark the campaign finished if it is still at ``version`` and not finished, *without* committing: the
    caller stores the session and the job in the same transaction and commits once. The UPDATE takes the
    write lock (SQLite) or the row lock (PostgreSQL) first, so a racing finish waits for this transaction and
    then matches no row: it raises CampaignConflict (after a rollback) and stores nothing."""
    done = db.execute(
        update(Campaign)
        .where(Campaign.id == campaign.id, Campaign.version == version, Campaign.status != "finished")
        .values(version=version + 1, updated_at=utcnow(), status="finished")
    )
    if done.rowcount != 1:
        db.rollback()
        raise CampaignConflict(campaign.id)


def campaign_parts(db: Session, campaign_id: int) -> list[bytes | list]:
    """The campaign's stored batches in order, each its parsed rows (bytes) or, for a batch stored before rows
    were parsed, its samples as posted (app.services.campaigns.measured_of reads both). Never the document."""
    rows = db.execute(
        select(CampaignBatch.id, CampaignBatch.arrays)
        .where(CampaignBatch.campaign_id == campaign_id)
        .order_by(CampaignBatch.seq)
    ).all()
    return [
        arrays if arrays is not None else db.scalar(select(CampaignBatch.samples).where(CampaignBatch.id == i))
        for i, arrays in rows
    ]


def save_campaign(
    db: Session, campaign: Campaign, version: int, batch: tuple[list, bytes] | None = None, **values: Any
) -> Campaign:
    """Store ``values`` on the campaign and the posted ``batch`` (samples as posted, parsed rows) if the campaign
    is still at ``version``, in one transaction (committed); raises CampaignConflict, storing nothing, when
    another request stored first (the caller re-reads and computes again)."""
    done = db.execute(
        update(Campaign)
        .where(Campaign.id == campaign.id, Campaign.version == version)
        .values(version=version + 1, updated_at=utcnow(), **values)
    )
    if done.rowcount != 1:
        db.rollback()
        raise CampaignConflict(campaign.id)
    if batch is not None:
        samples, arrays = batch
        db.add(
            CampaignBatch(
                campaign_id=campaign.id, seq=version + 1, n_samples=len(samples), samples=samples, arrays=arrays
            )
        )
    db.commit()
    db.refresh(campaign)
    return campaign
