"""Measurement sessions: upload as JSON or CSV (kept exactly as uploaded), read back."""

from __future__ import annotations

import json

from fastapi import APIRouter, HTTPException, Request
from starlette.concurrency import run_in_threadpool

from app.api.deps import SessionDep, SettingsDep
from app.api.routes.actuators import get_actuator
from app.db.models import MeasurementSession
from app.documents import parse_column_map, parse_csv_session, parse_json
from app.schemas import Id, SessionPublic
from kinematics.errors import InputError
from kinematics.geometry import Geometry
from kinematics.session import Noise, Session

router = APIRouter(tags=["sessions"])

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


def _number_query(query: dict, name: str, default: float | None) -> float | None:
    value = query.get(name)
    if value is None:
        return default
    try:
        return float(value)
    except ValueError:
        raise InputError(name, f"query parameter must be a number, got {value!r}") from None


@router.post(
    "/v1/actuators/{actuator_id}/sessions",
    status_code=201,
    response_model=SessionPublic,
    openapi_extra=SESSION_BODY,
)
async def upload_session(actuator_id: Id, request: Request, db: SessionDep, settings: SettingsDep) -> SessionPublic:
    """Upload a measurement session (Session JSON, or ``text/csv`` with header
    ``l1..l6,x,y,z,roll,pitch,yaw`` or ``...,qx,qy,qz,qw`` and the noise as query
    parameters ``position_mm``, ``orientation_deg``, ``leg_length_mm``; ``columns``
    maps a tracker export's headers, e.g. ``l1=Leg 1,...,qw=Q0``). mm and deg.
    """
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    body = await request.body()
    if len(body) > settings.max_body_bytes:
        raise HTTPException(413, f"body of {len(body)} bytes exceeds the limit of {settings.max_body_bytes}")
    csv_query = {k: request.query_params.get(k) for k in ("position_mm", "orientation_deg", "leg_length_mm", "columns")}
    # parsing 100,000 samples takes a while: off the event loop
    return await run_in_threadpool(_store_session, actuator_id, content_type, body, csv_query, db, settings)


def _store_session(actuator_id: int, content_type: str, body: bytes, csv_query: dict, db, settings) -> SessionPublic:
    actuator = get_actuator(db, actuator_id)
    geometry = Geometry.from_dict(actuator.geometry, "actuator.geometry")
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("body", "must be UTF-8 text") from None
    if not text.strip():
        raise InputError("body", "is empty: expected a Session JSON object or CSV")
    if content_type in ("application/json", ""):
        doc = parse_json(text, "body")
        session = Session.from_dict(doc, default_geometry=geometry, max_samples=settings.max_samples)
    elif content_type == "text/csv":
        position = _number_query(csv_query, "position_mm", None)
        orientation = _number_query(csv_query, "orientation_deg", None)
        if position is None or orientation is None:
            raise InputError(
                "position_mm", "CSV sessions need query parameters position_mm and orientation_deg (1 sigma)"
            )
        noise = Noise(position, orientation, _number_query(csv_query, "leg_length_mm", 0.0) or 0.0)
        session = parse_csv_session(
            text, "body", geometry, noise, parse_column_map(csv_query.get("columns"), "columns")
        )
        if session.n_samples > settings.max_samples:
            raise InputError("samples", f"{session.n_samples} samples exceed the limit of {settings.max_samples}")
    else:
        raise HTTPException(415, f"content type {content_type!r}: send application/json or text/csv")
    stored = MeasurementSession(
        actuator_id=actuator.id,
        content_type=content_type or "application/json",
        raw=text,
        document=json.loads(json.dumps(session.to_dict())),
        n_samples=session.n_samples,
    )
    db.add(stored)
    db.commit()
    return SessionPublic.of(stored, with_document=False)


@router.get("/v1/sessions/{session_id}", response_model=SessionPublic)
def read_session(session_id: Id, db: SessionDep) -> SessionPublic:
    """A stored session with its parsed document (mm, deg)."""
    stored = db.get(MeasurementSession, session_id)
    if stored is None:
        raise HTTPException(404, f"session {session_id} not found")
    return SessionPublic.of(stored, with_document=True)
