"""``GET /v1/presets``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from kinematics.geometry import PRESETS

router = APIRouter(prefix="/v1", tags=["presets"])


@router.get("/presets")
def list_presets() -> list[dict[str, Any]]:
    """Geometry presets with their workspaces (mm, deg)."""
    return [
        {
            "name": p.name,
            "description": p.description,
            "geometry": p.geometry.to_dict(),
            "workspace": p.workspace.to_dict(),
        }
        for p in PRESETS.values()
    ]
