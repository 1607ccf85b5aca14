"""A geometry's declared payload: the mass the platform carries and where its centre of mass is.

Declared on the Geometry document as ``"payload": {"mass_kg": m, "center_of_mass_mm": [x, y, z]}`` (the
centre of mass in the platform frame). The ``gravity-statics`` term then knows the load's direction
and moment and estimates one axial compliance per leg instead of four free coefficients
(docs/conditions.md, "Physics terms").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from kinematics.errors import InputError, validated

# beyond these no subreflector payload lies: a typo or a unit mistake (kg for t, mm for m)
MAX_PAYLOAD_KG = 1e5
MAX_CENTER_OF_MASS_MM = 1e5


def _mass(value: float) -> float:
    if not 0 < value <= MAX_PAYLOAD_KG:
        raise ValueError(f"expected a mass in (0, {MAX_PAYLOAD_KG:g}] kg, got {value!r}")
    return value


def _center_of_mass(value: list[float]) -> list[float]:
    if len(value) != 3 or max(abs(v) for v in value) > MAX_CENTER_OF_MASS_MM:
        raise ValueError(f"expected [x, y, z] in mm in the platform frame (each within {MAX_CENTER_OF_MASS_MM:g})")
    return value


class PayloadDoc(BaseModel):
    """The ``payload`` block of a Geometry document (kg, mm): its one definition (:meth:`Payload.from_dict` reads
    through it, the REST schemas use it)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    mass_kg: Annotated[float, AfterValidator(_mass)] = Field(
        json_schema_extra={"exclusiveMinimum": 0, "maximum": MAX_PAYLOAD_KG}, description="kg"
    )
    center_of_mass_mm: Annotated[list[float], AfterValidator(_center_of_mass)] = Field(
        json_schema_extra={"minItems": 3, "maxItems": 3}, description="x, y, z in the platform frame, mm"
    )


@dataclass(frozen=True)
class Payload:
    """The platform's payload.

    Attributes:
        mass_kg: its mass, kg (> 0).
        center_of_mass_mm: (3,) its centre of mass in the platform frame, mm.
    """

    mass_kg: float
    center_of_mass_mm: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """JSON form (kg, mm)."""
        return {"mass_kg": self.mass_kg, "center_of_mass_mm": self.center_of_mass_mm.tolist()}

    @classmethod
    def from_dict(cls, doc: Any, field_name: str = "payload") -> Payload:
        """Parse ``{"mass_kg", "center_of_mass_mm": [3]}`` (:class:`PayloadDoc`).

        Raises:
            InputError: naming the field, with the unit.
        """
        if not isinstance(doc, dict):
            raise InputError(field_name, "expected {mass_kg, center_of_mass_mm: [x, y, z] in the platform frame}")
        block = validated(PayloadDoc, doc, field_name, list(PayloadDoc.model_fields))
        return cls(float(block.mass_kg), np.array(block.center_of_mass_mm, dtype=float))
