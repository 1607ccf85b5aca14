"""Actuators: create, list, read; their sessions, calibration history, drift and pose-set designs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query

from app.api.deps import ActuatorDep, InteractiveDep, SessionDep
from app.api.schemas.corrections import ActuatorUpdate, ChangePublic
from app.api.schemas.documents import (
    MAX_ID,
    ActuatorCreate,
    ActuatorPublic,
    CalibrationSummary,
    SessionPublic,
    geometry_document,
)
from app.api.schemas.operations import (
    DesignCreate,
    DesignPublic,
    DriftPublic,
)
from app.db import corrections, crud
from app.services import use_cases
from app.services.summary import ensure_summaries
from factors.result.document import CalibrationResult
from kinematics.errors import InputError
from kinematics.geometry import Geometry

router = APIRouter(prefix="/actuators", tags=["actuators"])


@router.post("", status_code=201, response_model=ActuatorPublic)
def create_actuator(body: ActuatorCreate, db: SessionDep):
    """Register an actuator with its nominal geometry (a Geometry document or a preset name)."""
    from kinematics.limits import leg_limits

    geometry = Geometry.from_dict(geometry_document(body.geometry), "geometry")
    leg_limits(geometry, field="geometry.stroke_mm")  # a stroke that excludes home is refused
    fields = body.stored_fields({"priors", "condition_defaults"})
    try:
        return crud.create_actuator(
            db, body.name, geometry.to_dict(), fields["priors"], fields["condition_defaults"], body.required_accuracy_mm
        )
    except crud.NameTaken:
        raise HTTPException(409, f"an actuator named {body.name!r} exists already") from None


@router.patch("/{actuator_id}", response_model=ActuatorPublic)
def update_actuator(actuator: ActuatorDep, body: ActuatorUpdate, db: SessionDep):
    """Correct an actuator's name, priors, condition defaults or required accuracy (absent: unchanged; ``null``:
    cleared). Each change is kept in ``GET /v1/actuators/{id}/changes`` with its value before; calibrations made
    before keep the options they ran with. The geometry cannot change (a changed actuator is a new actuator)."""
    try:
        return corrections.update_actuator(db, actuator, body.stored_fields(body.model_fields_set))
    except crud.NameTaken:
        raise HTTPException(409, f"an actuator named {body.name!r} exists already") from None


@router.get("/{actuator_id}/changes", response_model=list[ChangePublic])
def list_changes(actuator: ActuatorDep, db: SessionDep):
    """The corrections made to the actuator and its records, newest first: fields changed (before, after),
    sessions removed, calibrations cancelled, each with its reason."""
    return corrections.list_changes(db, actuator.id)


@router.get("", response_model=list[ActuatorPublic])
def list_actuators(
    db: SessionDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
):
    """Actuators, oldest first."""
    return crud.list_actuators(db, limit, offset)


@router.get("/{actuator_id}", response_model=ActuatorPublic)
def read_actuator(actuator: ActuatorDep):
    """One actuator."""
    return actuator


@router.get("/{actuator_id}/sessions", response_model=list[SessionPublic])
def list_sessions(actuator: ActuatorDep, db: SessionDep) -> list[SessionPublic]:
    """The actuator's measurement sessions, newest first (documents omitted)."""
    return [SessionPublic.of(s, with_document=False) for s in crud.list_sessions(db, actuator.id)]


@router.get("/{actuator_id}/drift", response_model=DriftPublic)
def drift(
    actuator: ActuatorDep,
    db: SessionDep,
    from_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="earlier calibration")] = None,
    to_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="later calibration")] = None,
    threshold_mm: Annotated[
        float | None, Query(gt=0, le=1e3, description="practical threshold on the mean command change, mm")
    ] = None,
    threshold_deg: Annotated[float | None, Query(gt=0, le=90, description="... on orientation, deg")] = None,
) -> DriftPublic:
    """Has the actuator changed? Compares two succeeded calibrations through what they command.

    Default: the newest succeeded calibration against the previous comparable one of another session
    (same model and nominal; any frame convention). ``changed`` needs a significant change above the
    practical threshold (default: the larger predicted command error of the two).
    """
    if from_id is not None and from_id == to_id:
        raise InputError("from_id", f"from_id and to_id are both {to_id}: drift compares two different calibrations")
    done = {job.id: job for job in crud.succeeded_calibrations(db, actuator.id)}  # no result bodies loaded
    ensure_summaries(db, list(done.values()))
    order = list(done)
    to_id = to_id if to_id is not None else (order[0] if order else None)
    for cid in (from_id, to_id):
        if cid is not None and cid not in done:
            raise HTTPException(404, f"calibration {cid} is not a succeeded calibration of actuator {actuator.id}")
    if to_id is None:
        raise HTTPException(409, "drift needs two succeeded calibrations of this actuator")
    if from_id is None:  # not a re-run of the same session with other options, and a comparable model
        key = (done[to_id].summary or {}).get("comparison_key")
        earlier = [j for j in order if j < to_id and done[j].session_id != done[to_id].session_id]
        from_id = next((j for j in earlier if key and (done[j].summary or {}).get("comparison_key") == key), None)
        if from_id is None:
            raise HTTPException(409, f"no earlier comparable calibration of another session before {to_id}")
    a = CalibrationResult.from_dict(crud.load_result(db, from_id), "a")
    b = CalibrationResult.from_dict(crud.load_result(db, to_id), "b")
    doc = use_cases.drift(a, b, threshold_mm, threshold_deg)
    return DriftPublic(from_calibration=from_id, to_calibration=to_id, **doc)


@router.post("/{actuator_id}/designs", response_model=DesignPublic)
async def design(actuator: ActuatorDep, body: DesignCreate, interactive: InteractiveDep) -> dict:
    """Choose poses that identify the parameters best (mm, deg), within the actuator's workspace.

    Runs in the service's interactive worker process, not on a request thread.
    """
    from app.jobs.interactive import design_document
    from kinematics.limits import leg_limits

    stroke = tuple(body.stroke_mm) if body.stroke_mm else None
    leg_limits(Geometry.from_dict(actuator.geometry, "geometry"), stroke)  # refused now, as a 422
    options = {
        "samples": body.samples,
        "scale": body.scale,
        "criterion": body.criterion,
        "candidates": body.candidates,
        "stroke_mm": tuple(body.stroke_mm) if body.stroke_mm else None,
        "seed": body.seed,
        "time_budget_s": 10.0,
        "approach": body.approach,
        "leg_terms": tuple(body.leg_terms),
    }
    noise = body.noise.model_dump() if body.noise else None
    plan = None
    if body.conditions is not None:
        from kinematics.condition_plan import condition_plan

        c = body.conditions
        plan = condition_plan(c.terms, c.elevation_range_deg, c.temperature_range_c, body.samples)
        options["plan"] = plan
    doc = await interactive.run(design_document, actuator.geometry, noise, options, timeout_s=60)
    if plan is not None:
        doc["conditions"] = plan
    return doc


@router.get("/{actuator_id}/calibrations", response_model=list[CalibrationSummary])
def calibration_history(actuator: ActuatorDep, db: SessionDep) -> list[CalibrationSummary]:
    """The actuator's calibrations, newest first, with key figures."""
    out = []
    jobs = crud.list_calibrations(db, actuator.id)
    ensure_summaries(db, jobs)
    for job in jobs:
        s = job.summary or {}
        converged, validation_mm = s.get("converged"), s.get("validation_position_mm")
        out.append(
            CalibrationSummary(
                id=job.id,
                session_id=job.session_id,
                session_ids=job.session_ids,
                status=job.status,
                created_at=job.created_at,
                finished_at=job.finished_at,
                converged=converged,
                validation_position_mm=validation_mm,
                predicted_position_mm=s.get("predicted_position_mm"),
                model_adequate=s.get("model_adequate"),
                required_position_mm=s.get("required_position_mm"),
                meets_requirement=s.get("meets_requirement"),
            )
        )
    return out
