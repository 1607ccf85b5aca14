"""Collimation models (fit from wavefront-sensor data, read, list, report) and the command table they make with a
calibration of the same actuator (docs/collimation.md)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.responses import HTMLResponse
from starlette.concurrency import run_in_threadpool

from app.api.deps import ActuatorDep, InteractiveDep, SessionDep
from app.api.schemas.collimations import CollimationPublic, CollimationSummary, CommandTablePublic
from app.api.schemas.documents import Id
from app.core.formats import decode_text
from app.db import collimations, crud
from app.jobs.interactive import by_size
from app.services.collimations import command_table_document, fit_document
from kinematics.errors import InputError

router = APIRouter(tags=["collimations"])
FIT_TIMEOUT_S = 120.0  # --terms auto on 10,000 rows of five axes: ~2 s here
TABLE_TIMEOUT_S = 60.0

COLLIMATION_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": {
                    "type": "object",
                    "required": ["rows"],
                    "properties": {
                        "rows": {"type": "array", "items": {"type": "object"}},
                        "metadata": {"type": "object"},
                    },
                },
                "example": {"rows": [{"elevation_deg": 35.0, "temperature_c": 8.2, "z_mm": -1.31}]},
            },
            "text/csv": {"schema": {"type": "string"}, "example": "elevation_deg,temperature_c,Z (um)\n35,8.2,-1310\n"},
        },
    }
}
Terms = Annotated[str | None, Query(max_length=200, description="1,sin_el,cos_el,T (default), or auto")]
Columns = Annotated[str | None, Query(max_length=2000, description="CSV: z_mm=Focus,elevation_deg=EL,...")]
TemperatureColumns = Annotated[str | None, Query(max_length=2000, description="CSV: columns averaged, comma-separated")]


@router.post(
    "/actuators/{actuator_id}/collimations",
    status_code=201,
    response_model=CollimationPublic,
    openapi_extra=COLLIMATION_BODY,
)
async def upload_collimation(
    actuator: ActuatorDep,
    request: Request,
    response: Response,
    db: SessionDep,
    interactive: InteractiveDep,
    terms: Terms = None,
    columns: Columns = None,
    temperature_columns: TemperatureColumns = None,
) -> CollimationPublic:
    """Fit a collimation model to rows of ``elevation_deg``, ``temperature_c``, optional ``time`` and pose axes
    (``x_mm .. rz_deg``; CSV headers may carry units: ``Z (um)``, ``tilt x (arcsec)``), robustly per axis, bad
    wavefront solutions set aside whole; stored with the actuator's history. Bad input: 422 naming the row and
    field, nothing stored."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type not in ("application/json", "text/csv", ""):
        raise HTTPException(415, f"content type {content_type!r}: send application/json or text/csv")
    text, _ = decode_text(await request.body())
    if not text.strip():
        raise InputError("body", "is empty: expected collimation rows as JSON or CSV")
    csv = content_type == "text/csv"
    args = (text, csv, terms, columns, temperature_columns)
    model, data = await by_size(interactive, len(text), fit_document, *args, timeout_s=FIT_TIMEOUT_S)
    stored = await run_in_threadpool(
        collimations.create_collimation, db, actuator.id, content_type or "application/json", text, data, model
    )
    response.headers["Location"] = f"/v1/collimations/{stored.id}"
    return CollimationPublic.of(stored)


def _collimation(db, collimation_id: int):
    stored = collimations.get_collimation(db, collimation_id)
    if stored is None:
        raise HTTPException(404, f"collimation {collimation_id} not found")
    return stored


@router.get("/collimations/{collimation_id}", response_model=CollimationPublic)
def read_collimation(collimation_id: Id, db: SessionDep) -> CollimationPublic:
    """A stored collimation model."""
    return CollimationPublic.of(_collimation(db, collimation_id))


@router.get("/actuators/{actuator_id}/collimations", response_model=list[CollimationSummary])
def list_collimations(actuator: ActuatorDep, db: SessionDep) -> list[CollimationSummary]:
    """The actuator's collimation models, newest first (at most 100)."""
    return [CollimationSummary.of(c) for c in collimations.list_collimations(db, actuator.id)]


def _model_and_data(db, collimation_id: int) -> tuple[dict, dict]:
    stored = _collimation(db, collimation_id)
    return stored.model, stored.data


@router.get("/collimations/{collimation_id}/report", response_class=HTMLResponse)
async def collimation_report(collimation_id: Id, db: SessionDep, interactive: InteractiveDep) -> HTMLResponse:
    """The collimation model's HTML report: residuals against elevation and time per axis (bad solutions marked),
    the fit's curves with their 1-sigma band, the coefficients (rendered in a pool process)."""
    from app.web.collimation_report import collimation_report as render

    model, data = await run_in_threadpool(_model_and_data, db, collimation_id)
    return HTMLResponse(await interactive.run(render, model, data, f"collimation {collimation_id}", timeout_s=60))


def _table_inputs(db, actuator_id: int, calibration_id: int, collimation_id: int) -> tuple[str, dict]:
    job = crud.get_calibration(db, calibration_id, with_result=False)
    if job is None or job.actuator_id != actuator_id:
        raise InputError(
            "calibration_id", f"calibration {calibration_id} is not a calibration of actuator {actuator_id}"
        )
    if job.status != "succeeded":
        raise HTTPException(
            409, f"calibration {calibration_id} is {job.status}: commands come from a usable calibration"
        )
    stored = collimations.get_collimation(db, collimation_id)
    if stored is None or stored.actuator_id != actuator_id:
        raise InputError(
            "collimation_id", f"collimation {collimation_id} is not a collimation of actuator {actuator_id}"
        )
    return crud.result_text(db, calibration_id), stored.model


@router.get(
    "/actuators/{actuator_id}/command-table",
    response_model=CommandTablePublic,
    responses={200: {"content": {"text/csv": {}}}},
)
async def command_table(
    actuator: ActuatorDep,
    db: SessionDep,
    interactive: InteractiveDep,
    calibration_id: Annotated[int, Query(ge=1, le=2**63 - 1)],
    collimation_id: Annotated[int, Query(ge=1, le=2**63 - 1)],
    elevations: Annotated[str, Query(max_length=200, description="start:stop:step or a,b,c (deg)")],
    temperatures: Annotated[str, Query(max_length=200, description="start:stop:step or a,b,c (C)")],
    time: Annotated[str | None, Query(max_length=64, description="seconds or ISO 8601 (a drift term)")] = None,
    format: Annotated[Literal["json", "csv"], Query(description="json (default) or csv")] = "json",
):
    """Leg lengths over elevations x temperatures from a calibration and a collimation model of this actuator,
    each with its 1-sigma from both models' covariances; every point checked against the declared stroke and
    workspace (a point outside: 422 naming it). ``format=csv`` answers the table as CSV."""
    args = (db, actuator.id, calibration_id, collimation_id)
    result_text, model = await run_in_threadpool(_table_inputs, *args)
    doc = await interactive.run(
        command_table_document, result_text, model, elevations, temperatures, time, timeout_s=TABLE_TIMEOUT_S
    )
    if format == "csv":
        return Response(doc["csv"], media_type="text/csv")
    return {"calibration_id": calibration_id, "collimation_id": collimation_id, **doc["table"]}
