"""``GET /v1/presets``."""

from __future__ import annotations

from fastapi import APIRouter

from app import services
from app.schemas import PresetPublic

router = APIRouter(tags=["presets"])


@router.get("/presets", response_model=list[PresetPublic])
def list_presets() -> list[dict]:
    """Geometry presets with their workspaces (mm, deg)."""
    return services.presets()
