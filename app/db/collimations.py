"""Queries of collimation models (docs/collimation.md): store one, read one, list an actuator's newest first."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, defer

from app.db.models import Collimation


def create_collimation(
    db: Session, actuator_id: int, content_type: str, raw: str, data: dict[str, Any], model: dict[str, Any]
) -> Collimation:
    """Store a fitted collimation model with its data as uploaded and parsed (committed)."""
    summary = {
        "n_rows": model["n_rows"],
        "n_outliers": len(model["outliers"]),
        "axes": {axis: fit["terms"] for axis, fit in model["axes"].items()},
        "model_adequate": model["model_adequate"],
        "confounded": model["confounded"],
    }
    stored = Collimation(
        actuator_id=actuator_id, content_type=content_type, raw=raw, data=data, model=model, summary=summary
    )
    db.add(stored)
    db.commit()
    return stored


def get_collimation(db: Session, collimation_id: int) -> Collimation | None:
    """The collimation model with this id (its upload and rows not read), or None."""
    return db.get(Collimation, collimation_id, options=[defer(Collimation.raw), defer(Collimation.data)])


def list_collimations(db: Session, actuator_id: int, limit: int = 100) -> list[Collimation]:
    """An actuator's collimation models, newest first (summaries only: the bodies are not read)."""
    query = (
        select(Collimation)
        .options(defer(Collimation.raw), defer(Collimation.data), defer(Collimation.model))
        .where(Collimation.actuator_id == actuator_id)
        .order_by(Collimation.id.desc())
        .limit(limit)
    )
    return list(db.scalars(query))
