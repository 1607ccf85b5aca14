"""``GET /v1/presets``."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.schemas.documents import PresetPublic
from app.services import use_cases

router = APIRouter(tags=["presets"])


@router.get("/presets", response_model=list[PresetPublic])
def list_presets() -> list[dict]:
    """Geometry presets with their workspaces (mm, deg)."""
    return use_cases.presets()
