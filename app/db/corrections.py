"""The corrections an operator makes (an actuator's fields, a session removed, a calibration cancelled), each one
transaction with its entry in the actuator's history (the ``changes`` table). The other queries: :mod:`app.db.crud`."""

from __future__ import annotations

from typing import Any

from sqlalchemy import delete, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer

from app.db.crud import NameTaken
from app.db.models import Actuator, CalibrationJob, Campaign, Change, MeasurementSession, utcnow


class Finished(Exception):
    """The calibration finished (or was cancelled) before the cancel: ``status`` is what it is now."""

    def __init__(self, status: str) -> None:
        super().__init__(status)
        self.status = status


def update_actuator(db: Session, actuator: Actuator, fields: dict[str, Any]) -> Actuator:
    """Set an actuator's ``fields`` (name, priors, condition_defaults, required_accuracy_mm), logging each change
    ``[before, after]`` (committed); raises NameTaken for a name another actuator has."""
    changed = {k: [getattr(actuator, k), v] for k, v in fields.items() if getattr(actuator, k) != v}
    if not changed:
        return actuator
    for key, (_, value) in changed.items():
        setattr(actuator, key, value)
    db.add(Change(actuator_id=actuator.id, kind="actuator updated", target=f"actuator {actuator.id}", detail=changed))
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise NameTaken(fields.get("name")) from None
    return actuator


def session_users(db: Session, stored: MeasurementSession) -> tuple[list[int], list[int]]:
    """(calibration ids, campaign ids) that used a session (calibrated alone or with other sessions, or validated
    on)."""
    jobs = db.scalars(
        select(CalibrationJob)
        .options(defer(CalibrationJob.result))
        .where(CalibrationJob.actuator_id == stored.actuator_id)
    )
    calibrations = [
        j.id
        for j in jobs
        if stored.id == j.session_id
        or stored.id in (j.session_ids or [])
        or stored.id == (j.summary or {}).get("validation_session_id")
    ]
    return calibrations, list(db.scalars(select(Campaign.id).where(Campaign.session_id == stored.id)))


class RemovedAlready(Exception):
    """Another request removed (or erased) the session first."""


def remove_session(db: Session, stored: MeasurementSession, reason: str) -> tuple[bool, list[int]]:
    """Remove a session: marked removed (kept, its samples free to upload again) when a calibration or campaign
    used it, erased otherwise; logged (committed). Returns (whether it was erased, the calibrations that used it).

    One conditional statement decides a race between two processes (the row must still be unremoved); a calibration
    queued meanwhile by another process (PostgreSQL's foreign key refuses the erase) turns the erase into a mark.

    Raises:
        RemovedAlready: when another request removed it first (nothing written).
    """
    session_id, actuator_id, n_samples = stored.id, stored.actuator_id, stored.n_samples
    calibrations, campaigns = session_users(db, stored)
    unremoved = (MeasurementSession.id == session_id, MeasurementSession.removed_at.is_(None))
    mark = update(MeasurementSession).where(*unremoved)
    mark = mark.values(removed_at=utcnow(), removed_reason=reason, samples_sha256=None)
    erased = not (calibrations or campaigns)
    try:
        rows = db.execute(delete(MeasurementSession).where(*unremoved) if erased else mark).rowcount
        db.flush()
    except IntegrityError:  # used meanwhile: kept and marked instead
        db.rollback()
        erased, rows = False, db.execute(mark).rowcount
        calibrations = session_users(db, stored)[0]
    if not rows:
        db.rollback()
        raise RemovedAlready(session_id)
    detail = {"reason": reason, "n_samples": n_samples, "used_by_calibrations": calibrations}
    db.add(Change(actuator_id=actuator_id, kind="session removed", target=f"session {session_id}", detail=detail))
    db.commit()
    return erased, calibrations


def cancel_calibration(db: Session, job: CalibrationJob, reason: str) -> CalibrationJob:
    """Cancel a queued or running calibration (a running one's result is then discarded by its worker: the
    worker's finish matches only a running job), logged (committed).

    Raises:
        Finished: when the job had finished already (or was cancelled), naming its status.
    """
    error = {"title": "cancelled", "detail": f"cancelled by an operator: {reason}"}
    n = db.execute(
        update(CalibrationJob)
        .where(CalibrationJob.id == job.id, CalibrationJob.status.in_(("queued", "running")))
        .values(status="cancelled", error=error, finished_at=utcnow(), worker_id=None)
    ).rowcount
    if not n:
        db.rollback()
        db.refresh(job)
        raise Finished(job.status)
    target = f"calibration {job.id}"
    db.add(Change(actuator_id=job.actuator_id, kind="calibration cancelled", target=target, detail={"reason": reason}))
    db.commit()
    db.refresh(job)
    return job


def list_changes(db: Session, actuator_id: int, limit: int = 1000) -> list[Change]:
    """An actuator's corrections, newest first."""
    return list(
        db.scalars(select(Change).where(Change.actuator_id == actuator_id).order_by(Change.id.desc()).limit(limit))
    )
