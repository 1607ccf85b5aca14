"""Actuators: create, list, read; their sessions and calibration history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from app.api.deps import SessionDep
from app.db.models import Actuator, CalibrationJob, MeasurementSession
from app.schemas import (
    MAX_ID,
    ActuatorCreate,
    ActuatorPublic,
    CalibrationSummary,
    DesignCreate,
    DesignPublic,
    DriftPublic,
    Id,
    SessionPublic,
)
from kinematics.errors import InputError
from kinematics.geometry import Geometry

router = APIRouter(prefix="/v1/actuators", tags=["actuators"])


def get_actuator(db, actuator_id: int) -> Actuator:
    """The actuator or 404."""
    actuator = db.get(Actuator, actuator_id)
    if actuator is None:
        raise HTTPException(404, f"actuator {actuator_id} not found")
    return actuator


@router.post("", status_code=201, response_model=ActuatorPublic)
def create_actuator(body: ActuatorCreate, db: SessionDep) -> Actuator:
    """Register an actuator with its nominal geometry (a Geometry document or a preset name)."""
    raw = body.geometry if isinstance(body.geometry, str) else body.geometry.model_dump(exclude_none=True)
    geometry = Geometry.from_dict(raw, "geometry")
    actuator = Actuator(name=body.name, geometry=geometry.to_dict())
    db.add(actuator)
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise HTTPException(409, f"an actuator named {body.name!r} exists already") from None
    return actuator


@router.get("", response_model=list[ActuatorPublic])
def list_actuators(
    db: SessionDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[Actuator]:
    """Actuators, oldest first."""
    return list(db.scalars(select(Actuator).order_by(Actuator.id).limit(limit).offset(offset)))


@router.get("/{actuator_id}", response_model=ActuatorPublic)
def read_actuator(actuator_id: Id, db: SessionDep) -> Actuator:
    """One actuator."""
    return get_actuator(db, actuator_id)


@router.get("/{actuator_id}/sessions", response_model=list[SessionPublic])
def list_sessions(actuator_id: Id, db: SessionDep) -> list[SessionPublic]:
    """The actuator's measurement sessions, newest first (documents omitted)."""
    get_actuator(db, actuator_id)
    rows = db.scalars(
        select(MeasurementSession)
        .where(MeasurementSession.actuator_id == actuator_id)
        .order_by(MeasurementSession.id.desc())
    )
    return [SessionPublic.of(s, with_document=False) for s in rows]


def succeeded_calibrations(db, actuator_id: int) -> list[CalibrationJob]:
    """The actuator's succeeded calibrations, newest first."""
    return list(
        db.scalars(
            select(CalibrationJob)
            .where(CalibrationJob.actuator_id == actuator_id, CalibrationJob.status == "succeeded")
            .order_by(CalibrationJob.id.desc())
        )
    )


@router.get("/{actuator_id}/drift", response_model=DriftPublic)
def drift(
    actuator_id: Id,
    db: SessionDep,
    from_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="earlier calibration")] = None,
    to_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="later calibration")] = None,
) -> DriftPublic:
    """Has the actuator changed? Compares two succeeded calibrations (default: the last two)."""
    from factors.drift import compare

    get_actuator(db, actuator_id)
    done = {job.id: job for job in succeeded_calibrations(db, actuator_id)}
    order = list(done)
    to_id = to_id if to_id is not None else (order[0] if order else None)
    from_id = from_id if from_id is not None else (order[1] if len(order) > 1 else None)
    if from_id is None or to_id is None:
        raise HTTPException(409, "drift needs two succeeded calibrations of this actuator")
    for cid in (from_id, to_id):
        if cid not in done:
            raise HTTPException(404, f"calibration {cid} is not a succeeded calibration of actuator {actuator_id}")
    doc = compare(done[from_id].result, done[to_id].result)
    return DriftPublic(from_calibration=from_id, to_calibration=to_id, **doc)


@router.post("/{actuator_id}/designs", response_model=DesignPublic)
def design(actuator_id: Id, body: DesignCreate, db: SessionDep) -> dict:
    """Choose poses that identify the parameters best (mm, deg), within the actuator's workspace."""
    from app.documents import design_document
    from kinematics.design import design_poses
    from kinematics.geometry import workspace_for
    from kinematics.session import Noise
    from kinematics.simulate import noise_for_level

    geometry = Geometry.from_dict(get_actuator(db, actuator_id).geometry, "geometry")
    noise = Noise(**body.noise.model_dump()) if body.noise else noise_for_level("mid", 3)
    stroke = tuple(body.stroke_mm) if body.stroke_mm else None
    try:
        d = design_poses(
            geometry,
            workspace_for(geometry),
            noise,
            body.samples,
            scale=body.scale,
            criterion=body.criterion,
            n_candidates=body.candidates,
            stroke_mm=stroke,
            seed=body.seed,
        )
    except ValueError as exc:
        field, _, message = str(exc).partition(": ")
        raise InputError(field, message) from None
    return design_document(d)


@router.get("/{actuator_id}/calibrations", response_model=list[CalibrationSummary])
def calibration_history(actuator_id: Id, db: SessionDep) -> list[CalibrationSummary]:
    """The actuator's calibrations, newest first, with key figures."""
    get_actuator(db, actuator_id)
    rows = db.scalars(
        select(CalibrationJob).where(CalibrationJob.actuator_id == actuator_id).order_by(CalibrationJob.id.desc())
    )
    out = []
    for job in rows:
        result = job.result or {}
        validation = result.get("validation") or {}
        out.append(
            CalibrationSummary(
                id=job.id,
                session_id=job.session_id,
                status=job.status,
                created_at=job.created_at,
                finished_at=job.finished_at,
                converged=result.get("converged"),
                validation_position_mm=(validation.get("position_mm") or {}).get("mean"),
            )
        )
    return out
