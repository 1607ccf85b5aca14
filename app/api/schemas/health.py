"""The ``/health`` answer."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field


class Health(BaseModel):
    """Liveness and database status."""

    status: Literal["ok", "degraded"]
    version: str
    database: str
    solvers: Literal["ready", "starting", "none"] = Field(
        "none", description="the solver processes: starting (importing; jobs wait), ready, or none in this process"
    )
