"""Calibration jobs: start (202), poll, report, and kinematics with the calibrated model."""

from __future__ import annotations

from fastapi import APIRouter, Body, HTTPException, Request, Response
from fastapi.responses import HTMLResponse

from app.api.deps import SessionDep, SettingsDep
from app.db.models import CalibrationJob, MeasurementSession
from app.jobs.queue import enqueue
from app.schemas import (
    CalibrationAccepted,
    CalibrationCreate,
    CalibrationPublic,
    Id,
    LegLengthsIn,
    LegLengthsOut,
    PosesIn,
    PosesOut,
)
from factors.solver import CalibrationOptions
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.inverse import leg_lengths
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg

router = APIRouter(tags=["calibrations"])


def _job(db, calibration_id: int) -> CalibrationJob:
    job = db.get(CalibrationJob, calibration_id)
    if job is None:
        raise HTTPException(404, f"calibration {calibration_id} not found")
    return job


def _model(db, calibration_id: int) -> Geometry:
    job = _job(db, calibration_id)
    if job.status != "succeeded" or not job.result:
        raise HTTPException(409, f"calibration {calibration_id} is {job.status}, not succeeded")
    return Geometry.from_dict(job.result["model"], "model")


@router.post("/v1/sessions/{session_id}/calibrations", status_code=202, response_model=CalibrationAccepted)
def start_calibration(
    session_id: Id,
    request: Request,
    response: Response,
    db: SessionDep,
    settings: SettingsDep,
    body: CalibrationCreate | None = Body(None),
) -> CalibrationAccepted:
    """Queue a calibration of the session; answers at once with the job's URL (poll it)."""
    stored = db.get(MeasurementSession, session_id)
    if stored is None:
        raise HTTPException(404, f"session {session_id} not found")
    options = (body or CalibrationCreate()).model_dump()
    CalibrationOptions.from_dict(options)  # same validation as the solver, before queueing
    job = enqueue(db, stored.id, stored.actuator_id, options, settings.queue_limit)
    dispatcher = getattr(request.app.state, "dispatcher", None)
    if dispatcher is not None:
        dispatcher.wake.set()
    url = f"/v1/calibrations/{job.id}"
    response.headers["Location"] = url
    return CalibrationAccepted(id=job.id, status=job.status, url=url)


@router.get("/v1/calibrations/{calibration_id}", response_model=CalibrationPublic)
def read_calibration(calibration_id: Id, db: SessionDep) -> CalibrationJob:
    """Status of a calibration and, once succeeded, its Result document (SPEC section 2)."""
    return _job(db, calibration_id)


@router.get(
    "/v1/calibrations/{calibration_id}/report",
    response_class=HTMLResponse,
    responses={200: {"content": {"text/html": {}}}},
)
def calibration_report(calibration_id: Id, db: SessionDep) -> HTMLResponse:
    """The self-contained HTML report of a succeeded calibration."""
    from app.api.routes.actuators import succeeded_calibrations
    from app.report import render_report

    job = _job(db, calibration_id)
    if job.status != "succeeded" or not job.result:
        raise HTTPException(409, f"calibration {calibration_id} is {job.status}: no report yet")
    earlier = [j for j in succeeded_calibrations(db, job.actuator_id) if j.id < job.id]
    return HTMLResponse(render_report(job.result, earlier[0].result if earlier else None))


def _rows(values: list[list[float]], field: str, settings) -> list[list[float]]:
    if len(values) > settings.max_samples:
        raise InputError(field, f"{len(values)} rows exceed the limit of {settings.max_samples}")
    for k, row in enumerate(values):
        if len(row) != 6:
            raise InputError(f"{field}[{k}]", f"expected 6 numbers, got {len(row)}")
    return values


@router.post("/v1/calibrations/{calibration_id}/inverse-kinematics", response_model=LegLengthsOut)
def inverse_kinematics(calibration_id: Id, body: PosesIn, db: SessionDep, settings: SettingsDep) -> LegLengthsOut:
    """Leg lengths (mm) that put the calibrated model at the poses (mm, deg)."""
    import numpy as np

    model = _model(db, calibration_id)
    poses = poses_deg_to_rad(np.array(_rows(body.poses, "poses", settings), dtype=float))
    with np.errstate(all="ignore"):
        lengths = leg_lengths(model, poses)
    bad = np.flatnonzero(~np.all(np.isfinite(lengths), axis=1))
    if bad.size:
        raise InputError(f"poses[{bad[0]}]", "values too large: the leg lengths overflow (mm, deg expected)")
    return LegLengthsOut(leg_lengths=lengths.tolist())


@router.post("/v1/calibrations/{calibration_id}/forward-kinematics", response_model=PosesOut)
def forward(calibration_id: Id, body: LegLengthsIn, db: SessionDep, settings: SettingsDep) -> PosesOut:
    """Poses (mm, deg) the calibrated model reaches with the leg lengths (mm); null where none does."""
    import numpy as np

    model = _model(db, calibration_id)
    lengths = np.array(_rows(body.leg_lengths, "leg_lengths", settings), dtype=float)
    with np.errstate(all="ignore"):
        fk = forward_kinematics(model, lengths)
    poses = poses_rad_to_deg(fk.poses)
    return PosesOut(
        poses=[p.tolist() if ok else None for p, ok in zip(poses, fk.converged, strict=True)],
        converged=fk.converged.tolist(),
    )
