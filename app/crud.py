"""Database queries of the REST service (one place, no query in a route).

Every function takes a SQLAlchemy session and returns ORM rows or plain values;
lists are bounded, ordered and fetched in a fixed number of queries (no N+1).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db.models import Actuator, CalibrationJob, MeasurementSession


class NameTaken(Exception):
    """An actuator with this name exists."""


def create_actuator(
    db: Session, name: str, geometry: dict[str, Any], priors: dict | None = None, condition_defaults: dict | None = None
) -> Actuator:
    """Store a new actuator (committed); raises NameTaken for a duplicate name."""
    actuator = Actuator(name=name, geometry=geometry, priors=priors, condition_defaults=condition_defaults)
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
    counts = dict(
        db.execute(select(MeasurementSession.actuator_id, func.count()).group_by(MeasurementSession.actuator_id)).all()
    )
    latest_ids = select(func.max(CalibrationJob.id)).group_by(CalibrationJob.actuator_id)
    latest = {
        job.actuator_id: job for job in db.scalars(select(CalibrationJob).where(CalibrationJob.id.in_(latest_ids)))
    }
    return [(a, int(counts.get(a.id, 0)), latest.get(a.id)) for a in actuators]


def create_session(
    db: Session, actuator_id: int, content_type: str, raw: str, document: dict[str, Any], n_samples: int
) -> MeasurementSession:
    """Store a parsed session with its body as uploaded (committed)."""
    stored = MeasurementSession(
        actuator_id=actuator_id, content_type=content_type, raw=raw, document=document, n_samples=n_samples
    )
    db.add(stored)
    db.commit()
    return stored


def get_session(db: Session, session_id: int) -> MeasurementSession | None:
    """The stored session with this id, or None."""
    return db.get(MeasurementSession, session_id)


def list_sessions(db: Session, actuator_id: int) -> list[MeasurementSession]:
    """An actuator's sessions, newest first."""
    return list(
        db.scalars(
            select(MeasurementSession)
            .where(MeasurementSession.actuator_id == actuator_id)
            .order_by(MeasurementSession.id.desc())
        )
    )


def get_calibration(db: Session, calibration_id: int) -> CalibrationJob | None:
    """The calibration job with this id, or None."""
    return db.get(CalibrationJob, calibration_id)


def list_calibrations(db: Session, actuator_id: int) -> list[CalibrationJob]:
    """An actuator's calibrations, newest first."""
    return list(
        db.scalars(
            select(CalibrationJob).where(CalibrationJob.actuator_id == actuator_id).order_by(CalibrationJob.id.desc())
        )
    )


def succeeded_calibrations(db: Session, actuator_id: int) -> list[CalibrationJob]:
    """An actuator's succeeded calibrations, newest first."""
    return list(
        db.scalars(
            select(CalibrationJob)
            .where(CalibrationJob.actuator_id == actuator_id, CalibrationJob.status == "succeeded")
            .order_by(CalibrationJob.id.desc())
        )
    )


def previous_succeeded(db: Session, job: CalibrationJob) -> CalibrationJob | None:
    """The newest succeeded calibration of the same actuator before ``job`` from another session, or None.

    Another session: a re-run of the same measurements with other options is not a drift baseline.
    """
    return db.scalar(
        select(CalibrationJob)
        .where(
            CalibrationJob.actuator_id == job.actuator_id,
            CalibrationJob.status == "succeeded",
            CalibrationJob.id < job.id,
            CalibrationJob.session_id != job.session_id,
        )
        .order_by(CalibrationJob.id.desc())
        .limit(1)
    )


def result_summary(job: CalibrationJob) -> tuple[bool | None, float | None]:
    """(converged, mean validation position error in mm) of a job's stored result, without parsing all of it."""
    result = job.result or {}
    validation = result.get("validation") or {}
    return result.get("converged"), (validation.get("position_mm") or {}).get("mean")


def store_result(db: Session, job: CalibrationJob, result: dict[str, Any]) -> CalibrationJob:
    """Replace a job's stored result (a validation added to it), committed."""
    job.result = result
    db.commit()
    return job
