"""Response schemas of collimation models and command tables (docs/collimation.md). Units: mm, deg, C."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from app.api.schemas.documents import UtcDatetime
from factors.collimation.schema import CollimationModelPublic


class CollimationSummary(BaseModel):
    """A collimation model in an actuator's list (no model body)."""

    id: int
    actuator_id: int
    created_at: UtcDatetime
    n_rows: int
    n_outliers: int = Field(description="rows set aside as bad wavefront solutions")
    axes: dict[str, list[str]] = Field(description="each fitted axis and its basis terms")
    model_adequate: bool
    confounded: bool = Field(description="temperature and time correlated beyond |r| = 0.8 in the data")

    @classmethod
    def of(cls, stored) -> CollimationSummary:
        """The list view of a stored :class:`app.db.models.Collimation`."""
        return cls(id=stored.id, actuator_id=stored.actuator_id, created_at=stored.created_at, **stored.summary)


class CollimationPublic(BaseModel):
    """A stored collimation model: the model document (``outliers``, ``axes`` with terms, coefficients, standard
    errors and correlations, ``warnings``, ``model_adequate``, ``reasons``, ``ranges``)."""

    id: int
    actuator_id: int
    created_at: UtcDatetime
    model: CollimationModelPublic = Field(description="the model document (factors/collimation/schema.py)")

    @classmethod
    def of(cls, stored) -> CollimationPublic:
        """The public form of a stored :class:`app.db.models.Collimation`."""
        return cls(id=stored.id, actuator_id=stored.actuator_id, created_at=stored.created_at, model=stored.model)


class CommandTablePublic(BaseModel):
    """Leg lengths over an elevation x temperature grid: ``rows`` of ``elevation_deg, temperature_c, x_mm ..
    rz_deg`` (the pose, absolute), ``l1..l6`` and ``sigma_l1..sigma_l6`` (mm); the same legs as a polynomial per
    leg with its largest and RMS error over the grid; what was assumed (``notes``) and ``warnings``."""

    calibration_id: int
    collimation_id: int
    rows: list[dict[str, float]]
    polynomial: dict[str, Any]
    notes: list[str]
    warnings: list[str]
