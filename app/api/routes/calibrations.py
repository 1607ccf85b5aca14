"""Calibration jobs: start (202), poll, report, and kinematics with the calibrated model."""

from __future__ import annotations

from functools import partial
from typing import Annotated, Literal

import anyio
from fastapi import APIRouter, Body, HTTPException, Query, Response
from fastapi.responses import HTMLResponse
from sqlalchemy.exc import IntegrityError
from starlette.concurrency import run_in_threadpool

from app.api.deps import (
    ActuatorDep,
    CalibrationDep,
    InteractiveDep,
    SessionDep,
    SessionRecordDep,
    SettingsDep,
    SucceededCalibrationDep,
    WakeDep,
)
from app.api.schemas.documents import (
    CalibrationAccepted,
    CalibrationPublic,
    Id,
    MultiCalibrationCreate,
)
from app.api.schemas.operations import (
    LegLengthsIn,
    LegLengthsOut,
    PosesIn,
    PosesOut,
    RegistrationCreate,
    ReregistrationPublic,
    ValidationCreate,
)
from app.api.schemas.results import ValidationRunPublic
from app.api.stored_text import with_stored_text
from app.core.formats import pose_from_text
from app.db import corrections, crud
from app.jobs.interactive import by_size
from app.jobs.queue import enqueue
from app.services import use_cases
from factors.options import CalibrationOptions
from kinematics.errors import InputError

router = APIRouter(tags=["calibrations"])


@router.post("/sessions/{session_id}/calibrations", status_code=202, response_model=CalibrationAccepted)
def start_calibration(
    stored: SessionRecordDep,
    response: Response,
    db: SessionDep,
    settings: SettingsDep,
    wake: WakeDep,
    options: CalibrationOptions | None = Body(None),
) -> CalibrationAccepted:
    """Queue a calibration of the session; answers at once with the job's URL (poll it)."""
    _not_removed(stored, "session")
    chosen = _with_actuator_priors(options, stored.actuator)
    session_id = stored.id
    try:
        job = enqueue(db, session_id, stored.actuator_id, chosen, settings.queue_limit)
    except IntegrityError:  # erased by another process since it was read (the foreign key refuses the job)
        db.rollback()
        raise HTTPException(409, f"session {session_id} was removed meanwhile: not calibrated") from None
    return _accepted(job, response, wake)


@router.post("/actuators/{actuator_id}/calibrations", status_code=202, response_model=CalibrationAccepted)
def start_multi_session_calibration(
    actuator: ActuatorDep,
    body: MultiCalibrationCreate,
    response: Response,
    db: SessionDep,
    settings: SettingsDep,
    wake: WakeDep,
    interactive: InteractiveDep,
) -> CalibrationAccepted:
    """Queue one calibration of several sessions of the actuator (days, elevations, temperatures).

    They share the kinematic parameters (and the condition terms of ``options.terms``); each
    tracker-frame session keeps its own ``base_T_tracker`` (docs/conditions.md).
    """
    if len(set(body.sessions)) != len(body.sessions):
        raise InputError("sessions", "each session at most once")
    stored = []
    for k, session_id in enumerate(body.sessions):
        record = crud.get_session(db, session_id)
        if record is None or record.actuator_id != actuator.id:
            raise InputError(f"sessions[{k}]", f"session {session_id} is not a session of actuator {actuator.id}")
        _not_removed(record, f"sessions[{k}]")
        stored.append(record)
    total = sum(r.n_samples for r in stored)
    if total > settings.max_samples:
        raise InputError("sessions", f"{total} samples together exceed the limit of {settings.max_samples}")
    options = body.options or CalibrationOptions()
    texts = [crud.session_text(db, r.id) for r in stored]
    check = partial(by_size, interactive, sum(map(len, texts)), use_cases.check_sessions, texts, options)
    anyio.from_thread.run(check)  # refused now, not as a failed job; a big check in a pool process
    chosen = _with_actuator_priors(body.options, actuator)
    ids = body.sessions if len(body.sessions) > 1 else None
    job = enqueue(db, body.sessions[0], actuator.id, chosen, settings.queue_limit, session_ids=ids)
    return _accepted(job, response, wake)


def _not_removed(stored, field: str) -> None:
    """409 for a session an operator removed (its samples are no evidence any more)."""
    if stored.removed_at is not None:
        raise HTTPException(409, f"{field}: session {stored.id} was removed ({stored.removed_reason}): not calibrated")


def _with_actuator_priors(options: CalibrationOptions | None, actuator) -> dict:
    """The options to queue: the request's, the actuator's priors, condition defaults and required accuracy where
    it set none."""
    chosen = (options or CalibrationOptions()).model_dump(mode="json")
    if chosen["priors"] is None and actuator is not None and actuator.priors:
        chosen["priors"] = actuator.priors  # the actuator's tolerance priors are the default
    given = options.model_fields_set if options is not None else set()
    for key, value in ((actuator.condition_defaults or {}) if actuator is not None else {}).items():
        if key not in given:
            chosen[key] = value
    if "required_accuracy_mm" not in given and actuator is not None and actuator.required_accuracy_mm:
        chosen["required_accuracy_mm"] = actuator.required_accuracy_mm  # the gate's default threshold
    return chosen


def _accepted(job, response: Response, wake) -> CalibrationAccepted:
    wake()
    url = f"/v1/calibrations/{job.id}"
    response.headers["Location"] = url
    return CalibrationAccepted(id=job.id, status=job.status, url=url)


@router.get("/calibrations/{calibration_id}", response_model=CalibrationPublic, response_model_exclude_unset=True)
def read_calibration(calibration_id: Id, db: SessionDep) -> Response:
    """Status of a calibration and, once succeeded, its Result document (docs/formats.md), sent as the text
    stored (~600 bytes a sample: never parsed and serialised again here)."""
    job = crud.get_calibration(db, calibration_id, with_result=False)
    if job is None:
        raise HTTPException(404, f"calibration {calibration_id} not found")
    head = CalibrationPublic.model_validate(
        {f: getattr(job, f) for f in CalibrationPublic.model_fields if f != "result"}
    )
    return with_stored_text(head, "result", crud.result_text(db, job.id))


@router.post("/calibrations/{calibration_id}/cancel", response_model=CalibrationPublic)
def cancel_calibration(
    job: CalibrationDep,
    db: SessionDep,
    reason: Annotated[str, Query(min_length=1, max_length=500, description="why (kept in the history)")],
):
    """Cancel a queued or running calibration: its status becomes ``cancelled`` with the reason (a running one's
    result is discarded when its worker finishes); logged in ``GET /v1/actuators/{id}/changes``. 409 when it
    had finished already."""
    try:
        return corrections.cancel_calibration(db, job, reason)
    except corrections.Finished as exc:
        raise HTTPException(409, f"calibration {job.id} is {exc.status} already: nothing to cancel") from None


@router.get(
    "/calibrations/{calibration_id}/report",
    response_class=HTMLResponse,
    responses={200: {"content": {"text/html": {}}}},
)
async def calibration_report(calibration_id: Id, db: SessionDep, interactive: InteractiveDep) -> HTMLResponse:
    """The self-contained HTML report of a calibration with a result (rendered off the request threads, cached).

    A calibration the quality gate failed keeps its result: its report says "not usable" first.
    """
    result, previous, context = await run_in_threadpool(_report_inputs, db, calibration_id)
    return HTMLResponse(await interactive.report(result, previous, context))


def _report_inputs(db, calibration_id: int) -> tuple[str, str | None, dict]:
    """(the Result's text, the previous comparable one's or None, the report's context), read as stored."""
    job = crud.get_calibration(db, calibration_id, with_result=False)
    if job is None:
        raise HTTPException(404, f"calibration {calibration_id} not found")
    result = crud.result_text(db, job.id)
    if result is None or result == "null":
        raise HTTPException(409, f"calibration {job.id} is {job.status}: no report yet")
    drift = (job.summary or {}).get("drift") or {}
    previous_id = drift["from_id"] if "from_id" in drift else getattr(crud.previous_succeeded(db, job), "id", None)
    previous = None if previous_id is None else crud.result_text(db, previous_id)
    stored = crud.get_session(db, job.session_id)
    context = {
        "actuator": stored.actuator.name if stored and stored.actuator else None,
        "session": f"sessions {', '.join(map(str, job.session_ids))}"
        if job.session_ids
        else f"session {job.session_id}",
        "date": f"{job.finished_at or job.created_at:%Y-%m-%d %H:%M} UTC",
        "metadata": crud.session_metadata(db, stored.id) if stored else {},
        "session_ids": job.session_ids,
    }
    return result, None if previous in (None, "null") else previous, context


def _rows(values: list[list[float]], field: str, max_rows: int) -> list[list[float]]:
    if len(values) > max_rows:
        raise InputError(field, f"{len(values)} rows exceed the limit of {max_rows}")
    return values


# Up to this many rows kinematics answer on the request thread (IK of 1,000 poses: ~1 ms); more go to the pool.
INLINE_ROWS = 1000


async def _kinematics(kind: str, calibration, rows, body, interactive):
    """IK or FK with the calibrated model: small requests inline, large ones in the interactive pool."""
    import numpy as np

    from app.jobs.interactive import kinematics_document

    conditions = _conditions(body.conditions)
    if len(rows) <= INLINE_ROWS:
        fn = use_cases.inverse_kinematics if kind == "ik" else use_cases.forward_kinematics
        return fn(
            calibration.model,
            np.array(rows, dtype=float),
            allow_outside_limits=body.allow_outside_limits,
            terms=calibration.terms,
            conditions=conditions,
            leg_terms=calibration.leg_terms(body.approach, body.previous_leg_lengths),
        )
    block = calibration.job.result.get("conditions")
    options = {
        "allow_outside_limits": body.allow_outside_limits,
        "terms": None if block is None else block["estimates"],
        "conditions": None if conditions is None else conditions.tolist(),
        "leg_terms": calibration.job.result.get("leg_terms"),
        "approach": body.approach,
        "previous_leg_lengths": body.previous_leg_lengths,
    }
    model = calibration.job.result["model"]
    return await interactive.run(kinematics_document, kind, model, rows, options, timeout_s=60)


@router.post("/calibrations/{calibration_id}/inverse-kinematics", response_model=LegLengthsOut)
async def inverse_kinematics(
    calibration: SucceededCalibrationDep, body: PosesIn, settings: SettingsDep, interactive: InteractiveDep
) -> dict:
    """Leg lengths (mm) that put the calibrated model at the poses (mm, deg)."""
    rows = _rows(body.poses, "poses", settings.max_samples)
    return await _kinematics("ik", calibration, rows, body, interactive)


@router.post("/calibrations/{calibration_id}/forward-kinematics", response_model=PosesOut)
async def forward_kinematics(
    calibration: SucceededCalibrationDep, body: LegLengthsIn, settings: SettingsDep, interactive: InteractiveDep
) -> dict:
    """Poses (mm, deg) the calibrated model reaches with the leg lengths (mm); null where none does."""
    rows = _rows(body.leg_lengths, "leg_lengths", settings.max_samples)
    return await _kinematics("fk", calibration, rows, body, interactive)


def _conditions(body):
    import numpy as np

    return None if body is None else np.array([body.elevation_deg, body.temperature_c])


@router.get(
    "/calibrations/{calibration_id}/model",
    responses={
        200: {
            "description": "the calibrated Geometry document (json) or a per-leg table with sigmas (csv, yaml)",
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/GeometryPublic"}},
                "text/csv": {"schema": {"type": "string"}},
                "application/yaml": {},  # a YAML document (docs/control-software.md), parsed by YAML-aware tools
            },
            "headers": {
                "X-Subcal-Condition-Terms": {
                    "description": "set when the model has condition terms: the json Geometry is the model at its "
                    "reference conditions; yaml carries the terms, compensation a pose-space table",
                    "schema": {"type": "string"},
                }
            },
        }
    },
)
def model(
    calibration: SucceededCalibrationDep,
    format: Annotated[
        Literal["json", "csv", "yaml", "compensation"],
        Query(description="json, csv or yaml (with sigmas); compensation: a pose-space table (condition terms)"),
    ] = "json",
    reference_pose: Annotated[
        str | None,
        Query(
            max_length=200,
            description="compensation: the pose the table is fitted at, x,y,z,roll,pitch,yaw (mm, deg); default home",
        ),
    ] = None,
) -> Response:
    """The calibrated model for a control system (docs/formats.md; CSV and YAML carry the 1-sigma values).

    ``compensation`` (models with condition terms): per-axis polynomial pose corrections in elevation
    and temperature at home, with their residual over the workspace (docs/conditions.md).
    """
    from app.services.export import export_model, terms_header

    result = calibration.result
    pose = None
    if reference_pose is not None:
        pose = pose_from_text(reference_pose, "reference_pose")
    text, media_type = export_model(result, format, pose)
    header = terms_header(result)
    return Response(text, media_type=media_type, headers={"X-Subcal-Condition-Terms": header} if header else None)


def _held_out(db, calibration, session_id: int) -> str:
    """The stored Session document (as text: the pool process parses it) of a session of the calibration's
    actuator, or 404."""
    stored = crud.get_session(db, session_id)
    if stored is None or stored.actuator_id != calibration.job.actuator_id:
        raise HTTPException(404, f"session {session_id} is not a session of this calibration's actuator")
    return crud.session_text(db, session_id)


@router.post("/calibrations/{calibration_id}/validations", response_model=ValidationRunPublic)
async def validate(
    calibration: SucceededCalibrationDep, body: ValidationCreate, db: SessionDep, interactive: InteractiveDep
) -> dict:
    """Accuracy on a held-out session (measured basis: FK of its legs against its poses, the nominal beside it,
    per-sample errors), stored with the calibration: its report, history and UI show it from then on.

    Tracker-frame sessions from another campaign: ``reregister`` re-fits the tracker's pose first. Solved in
    the interactive worker process (a 503 with Retry-After when it is busy), never on a request thread.
    """
    from app.jobs.interactive import validation_document

    session = _held_out(db, calibration, body.session_id)
    job = calibration.job
    own = body.session_id == job.session_id or body.session_id in (job.session_ids or [])
    if own and not body.in_sample:
        raise InputError(
            "session_id",
            f"session {body.session_id} is a session calibration {job.id} was computed from: that is no held-out "
            'accuracy. Validate on another session, or send "in_sample": true for an in-sample check (stored as such)',
        )
    args = (job.result, session, body.reregister, body.in_sample or own)
    validation, stored, summary = await interactive.run(validation_document, *args, timeout_s=60)
    crud.store_result(db, job, stored, {**summary, "validation_session_id": body.session_id})  # a use of it
    return {**validation, "session_id": body.session_id, "reregistered": body.reregister}


@router.post("/calibrations/{calibration_id}/registrations", response_model=ReregistrationPublic)
async def reregister(
    calibration: SucceededCalibrationDep, body: RegistrationCreate, db: SessionDep, interactive: InteractiveDep
) -> dict:
    """Re-register a moved tracker: its pose for a new tracker-frame session, the calibrated model fixed.

    Answers the registration (not stored) and the session's measured-basis validation through it; solved once,
    in the interactive worker process.
    """
    from app.jobs.interactive import registration_document

    session = _held_out(db, calibration, body.session_id)
    args = (calibration.job.result, session, body.estimate_target)
    return await interactive.run(registration_document, *args, timeout_s=60)
