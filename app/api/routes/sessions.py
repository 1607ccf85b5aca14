"""Measurement sessions: upload as JSON or CSV, read back."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from app.api.deps import ActuatorDep, InteractiveDep, SessionDep, SessionRecordDep, SettingsDep
from app.api.schemas.corrections import SessionRemoved
from app.api.schemas.documents import SessionPublic
from app.api.stored_text import with_stored_text
from app.core.formats import decode_text
from app.db import corrections, crud
from app.jobs.interactive import by_size
from app.services.stored_sessions import prepare_upload
from kinematics.errors import InputError
from kinematics.session import Noise

router = APIRouter(tags=["sessions"])
UPLOAD_TIMEOUT_S = 300.0  # 100,000 samples parse, check and serialise in ~10 s on this 2-core machine

SESSION_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/SessionCreate"}},
            "text/csv": {
                "schema": {"type": "string"},
                "example": "l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw\n"
                "657.5005,657.5005,657.5613,657.5004,657.5004,657.5613,0,0,564.124,0,0,0\n",
            },
        },
    }
}


def _csv_noise(position_mm: float | None, orientation_deg: float | None, leg_length_mm: float) -> Noise:
    """The declared noise of a CSV upload, from its query parameters (1 sigma, mm and deg)."""
    if position_mm is None or orientation_deg is None:
        raise InputError("position_mm", "CSV sessions need query parameters position_mm and orientation_deg (1 sigma)")
    return Noise(position_mm, orientation_deg, leg_length_mm)


@router.post(
    "/actuators/{actuator_id}/sessions",
    status_code=201,
    response_model=SessionPublic,
    openapi_extra=SESSION_BODY,
)
async def upload_session(
    actuator: ActuatorDep,
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    interactive: InteractiveDep,
    position_mm: Annotated[float | None, Query(gt=0, le=1e4, description="CSV: 1-sigma position noise, mm")] = None,
    orientation_deg: Annotated[float | None, Query(gt=0, le=90, description="CSV: 1-sigma angle noise, deg")] = None,
    leg_length_mm: Annotated[float, Query(ge=0, le=1e4, description="CSV: 1-sigma leg noise, mm")] = 0.0,
    columns: Annotated[str | None, Query(max_length=2000, description="CSV: l1=Leg 1,...,qw=Q0")] = None,
) -> SessionPublic:
    """Upload a measurement session (Session JSON, or ``text/csv`` with header
    ``l1..l6,x,y,z,roll,pitch,yaw`` or ``...,qx,qy,qz,qw`` and the noise as query
    parameters ``position_mm``, ``orientation_deg``, ``leg_length_mm``; ``columns``
    maps a tracker export's headers, e.g. ``l1=Leg 1,...,qw=Q0``). mm and deg.
    Bad input is refused with a problem document naming field and sample; nothing is stored then.
    """
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type not in ("application/json", "text/csv", ""):
        raise HTTPException(415, f"content type {content_type!r}: send application/json or text/csv")
    csv_only = {"position_mm": position_mm, "orientation_deg": orientation_deg, "columns": columns}
    csv_only["leg_length_mm"] = leg_length_mm or None
    given = [name for name, value in csv_only.items() if value is not None]
    if content_type != "text/csv" and given:
        raise InputError(
            given[0],
            f"the query parameters {given} apply to text/csv uploads only: a JSON session carries its noise in "
            '"noise" (mm, deg) and needs no column map',
        )
    body = await request.body()
    text, decoded = decode_text(body)  # UTF-8 (a BOM is accepted), else Windows-1252 and a warning
    if not text.strip():
        raise InputError("body", "is empty: expected a Session JSON object or CSV")
    csv = None
    if content_type == "text/csv":
        csv = {"noise": _csv_noise(position_mm, orientation_deg, leg_length_mm).to_dict(), "columns": columns}
    args = (text, actuator.geometry, settings.max_samples, csv)
    prepared = await by_size(interactive, len(text), prepare_upload, *args, timeout_s=UPLOAD_TIMEOUT_S)
    try:
        stored = await run_in_threadpool(
            crud.create_session,
            db,
            actuator.id,
            content_type or "application/json",
            text,
            prepared.text,
            prepared.n_samples,
            prepared.summary,
            digest=prepared.digest,
        )
    except crud.DuplicateSession as exc:
        raise duplicate_conflict(exc) from None
    warnings = [decoded, *prepared.warnings] if decoded else prepared.warnings
    return SessionPublic.of(stored, with_document=False, warnings=warnings)


def duplicate_conflict(exc: crud.DuplicateSession) -> HTTPException:
    """409 naming the stored session with the same samples (the same evidence is counted once)."""
    return HTTPException(
        409,
        f"these samples are stored already as session {exc.existing} (/v1/sessions/{exc.existing}) of this "
        "actuator: the same measurements uploaded twice would count twice as evidence; calibrate that session",
    )


@router.get("/sessions/{session_id}", response_model=SessionPublic)
def read_session(stored: SessionRecordDep, db: SessionDep) -> Response:
    """A stored session with its parsed document (mm, deg). The document is sent as the text stored, never
    parsed and serialised again here (that would hold the process's GIL for most of a second at 100,000
    samples); a document an older version stored with a lone surrogate is repaired first."""
    return with_stored_text(SessionPublic.of(stored, with_document=False), "document", crud.session_text(db, stored.id))


Reason = Annotated[str, Query(min_length=1, max_length=500, description="why (kept in the actuator's history)")]


@router.delete("/sessions/{session_id}", response_model=SessionRemoved)
def remove_session(stored: SessionRecordDep, db: SessionDep, reason: Reason) -> SessionRemoved:
    """Remove a bad or duplicate session: erased when no calibration or campaign used it, else kept and marked
    removed (its calibrations stay as they were; it leaves the session list, cannot be calibrated again, and its
    samples may be uploaded again). Logged in ``GET /v1/actuators/{id}/changes`` with the reason."""
    if stored.removed_at is not None:
        raise HTTPException(409, f"session {stored.id} was removed already ({stored.removed_reason})")
    session_id = stored.id
    try:
        erased, used = corrections.remove_session(db, stored, reason)
    except corrections.RemovedAlready:
        raise HTTPException(409, f"session {session_id} was removed already, by another request") from None
    return SessionRemoved(id=session_id, erased=erased, used_by_calibrations=used)
