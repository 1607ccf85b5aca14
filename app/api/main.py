"""The ``/v1`` API router: one router per resource, all behind the bearer token."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.api.deps import reject_unknown_query, require_token
from app.api.routes import actuators, calibrations, campaigns, collimations, presets, sessions

api_router = APIRouter(prefix="/v1", dependencies=[Depends(require_token), Depends(reject_unknown_query)])
api_router.include_router(presets.router)
api_router.include_router(actuators.router)
api_router.include_router(sessions.router)
api_router.include_router(calibrations.router)
api_router.include_router(campaigns.router)
api_router.include_router(collimations.router)
