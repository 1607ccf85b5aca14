"""FastAPI dependencies as ``Annotated`` aliases: database, settings, auth, and the resources of a path.

Routes declare what they need (``ActuatorDep``, ``SucceededCalibrationDep``)
and never reach into ``app.state`` themselves; tests replace any of these with
``app.dependency_overrides``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy.orm import Session

from app.api.schemas.documents import Id
from app.core.config import Settings
from app.core.security import request_session_cookie, session_cookie_valid, token_matches
from app.db import crud
from app.db.models import Actuator, CalibrationJob, MeasurementSession
from app.jobs.interactive import InteractivePool
from factors.result.document import CalibrationResult
from kinematics.errors import InputError
from kinematics.geometry import Geometry


def get_db(request: Request) -> Iterator[Session]:
    """A database session per request."""
    with request.app.state.sessionmaker() as db:
        yield db


def get_settings(request: Request) -> Settings:
    """The app's settings."""
    return request.app.state.settings


def get_token(request: Request) -> str:
    """The API token in use."""
    return request.app.state.api_token


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
TokenDep = Annotated[str, Depends(get_token)]


def require_token(request: Request, token: TokenDep) -> None:
    """Bearer token on every /v1 call; the browser session cookie is accepted for GET."""
    header = request.headers.get("authorization", "")
    scheme, _, presented = header.partition(" ")
    if scheme.lower() == "bearer" and token_matches(presented.strip(), token):
        return
    if request.method == "GET" and session_cookie_valid(request_session_cookie(request), token):
        return
    if request.method == "GET" and "text/html" in request.headers.get("accept", "") and not header:
        # a browser navigating without a session: to the login page, not a JSON 401
        raise HTTPException(303, "sign in first", headers={"Location": "/login"})
    raise HTTPException(401, "missing or wrong bearer token", headers={"WWW-Authenticate": "Bearer"})


_ALLOWED_QUERY: dict[int, frozenset[str]] = {}


def _query_names(dependant) -> set[str]:
    """Query parameter names a route declares, its dependencies' included."""
    names = {p.alias for p in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _query_names(sub)
    return names


def reject_unknown_query(request: Request) -> None:
    """Unknown query parameters are refused, as unknown JSON fields are (a typo must not pass silently)."""
    route = request.scope.get("route")
    if route is None or not request.query_params:
        return
    allowed = _ALLOWED_QUERY.get(id(route))
    if allowed is None:
        allowed = frozenset(_query_names(route.dependant))
        _ALLOWED_QUERY[id(route)] = allowed
    extra = sorted(set(request.query_params) - allowed)
    if extra:
        raise InputError(extra[0], f"unknown query parameter; this route takes {sorted(allowed) or 'none'}")


def wake_dispatcher(request: Request):
    """A callable that wakes the job dispatcher (a no-op when this process runs none)."""
    dispatcher = getattr(request.app.state, "dispatcher", None)
    return dispatcher.wake.set if dispatcher is not None else (lambda: None)


WakeDep = Annotated[object, Depends(wake_dispatcher)]


def get_interactive(request: Request) -> InteractivePool:
    """The process pool for design and report rendering."""
    return request.app.state.interactive


InteractiveDep = Annotated[InteractivePool, Depends(get_interactive)]


def get_actuator(actuator_id: Id, db: SessionDep) -> Actuator:
    """The actuator of the path, or 404."""
    actuator = crud.get_actuator(db, actuator_id)
    if actuator is None:
        raise HTTPException(404, f"actuator {actuator_id} not found")
    return actuator


def get_session_record(session_id: Id, db: SessionDep) -> MeasurementSession:
    """The stored session of the path, or 404."""
    stored = crud.get_session(db, session_id)
    if stored is None:
        raise HTTPException(404, f"session {session_id} not found")
    return stored


def get_calibration(calibration_id: Id, db: SessionDep) -> CalibrationJob:
    """The calibration job of the path, or 404."""
    job = crud.get_calibration(db, calibration_id)
    if job is None:
        raise HTTPException(404, f"calibration {calibration_id} not found")
    return job


CalibrationDep = Annotated[CalibrationJob, Depends(get_calibration)]


class Succeeded:
    """A succeeded calibration: the job, its calibrated model and (parsed on first use) its typed result."""

    def __init__(self, job: CalibrationJob):
        self.job = job
        self._result: CalibrationResult | None = None

    @property
    def model(self) -> Geometry:
        """The calibrated model (cheap: the rest of the result is not parsed)."""
        return Geometry.from_dict(self.job.result["model"], "result.model")

    @property
    def terms(self):
        """The model's condition terms (:class:`kinematics.conditions.ConditionTerms`), or None."""
        from kinematics.conditions import ConditionTerms

        block = self.job.result.get("conditions")
        return None if block is None else ConditionTerms.from_dict(block["estimates"], "result.conditions.estimates")

    def leg_terms(self, approach: str, previous: list[float] | None = None):
        """The model's leg terms (:class:`kinematics.leg_terms.LegCorrection`) commanded under ``approach``, or
        None."""
        from kinematics.leg_terms import LegCorrection

        return LegCorrection.from_result_block(self.job.result.get("leg_terms"), approach, previous)

    @property
    def result(self) -> CalibrationResult:
        """The typed Result."""
        if self._result is None:
            self._result = CalibrationResult.from_dict(self.job.result, "result")
        return self._result


def _not_succeeded(job: CalibrationJob) -> str:
    """Why a calibration cannot command the actuator, and what to change."""
    if job.status in ("queued", "running"):
        return f"calibration {job.id} is {job.status}: poll GET /v1/calibrations/{job.id} until it has succeeded"
    error = job.error or {}
    if job.status == "cancelled":
        return f"calibration {job.id} was {error.get('detail', 'cancelled')}: calibrate the session again to use it"
    if error.get("field") == "quality":
        return (
            f"calibration {job.id} failed the quality gate: {error.get('detail', '')}. Re-measure or fix the session "
            "(its report says what to look at), or calibrate again with options.quality_gate false to use it anyway"
        )
    return f"calibration {job.id} failed: {error.get('detail', 'see its error')}; fix the input and calibrate again"


def get_succeeded_calibration(job: CalibrationDep) -> Succeeded:
    """The calibration of the path, or 409 while it has no result."""
    if job.status != "succeeded" or not job.result:
        raise HTTPException(409, _not_succeeded(job))
    return Succeeded(job)


ActuatorDep = Annotated[Actuator, Depends(get_actuator)]
SessionRecordDep = Annotated[MeasurementSession, Depends(get_session_record)]
SucceededCalibrationDep = Annotated[Succeeded, Depends(get_succeeded_calibration)]
