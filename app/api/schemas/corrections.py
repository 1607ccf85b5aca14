"""Schemas of the corrections an operator makes (PATCH an actuator, remove a session, cancel a job) and of the
history that keeps them (``GET /v1/actuators/{id}/changes``). Units: mm."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field, field_validator

from app.api.schemas.documents import ActuatorFields, UtcDatetime, readable_name


class ActuatorUpdate(ActuatorFields):
    """Body of ``PATCH /v1/actuators/{id}``: the fields to change (absent: unchanged; ``null``: cleared, not the
    name). The geometry cannot change: a changed actuator is a new actuator. Each change is kept in the history."""

    name: str | None = Field(None, min_length=1, max_length=200)
    geometry: Any = Field(None, description="not changeable: refused naming the reason")

    @field_validator("geometry")
    @classmethod
    def _geometry_fixed(cls, value: Any) -> None:
        raise ValueError(
            "cannot change: a changed actuator is a new actuator (register it under a new name, e.g. with a "
            "revision suffix), so that its calibrations and drift stay comparable"
        )

    @field_validator("name")
    @classmethod
    def _readable_name(cls, name: str | None) -> str:  # overrides the parent's: null is no name
        if name is None:
            raise ValueError("an actuator keeps a name: give the new one, or leave name out")
        return readable_name(name)


class ChangePublic(BaseModel):
    """One correction in an actuator's history."""

    id: int
    at: UtcDatetime
    kind: str = Field(description='"actuator updated", "session removed" or "calibration cancelled"')
    target: str = Field(description='"actuator 3", "session 12", "calibration 40"')
    detail: dict[str, Any] = Field(description="per changed field [before, after]; the reason")


class SessionRemoved(BaseModel):
    """The answer of ``DELETE /v1/sessions/{id}``."""

    id: int
    erased: bool = Field(description="true: no calibration used it, it is gone; false: kept, marked removed")
    used_by_calibrations: list[int]
