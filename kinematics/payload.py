"""A geometry's declared payload: the mass the platform carries and where its centre of mass is.

Declared on the Geometry document as ``"payload": {"mass_kg": m, "center_of_mass_mm": [x, y, z]}`` (the
centre of mass in the platform frame). The ``gravity-statics`` term then knows the load's direction
and moment and estimates one axial compliance per leg instead of four free coefficients
(docs/conditions.md, "Physics terms").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinematics.errors import InputError, unknown_fields

# beyond these no subreflector payload lies: a typo or a unit mistake (kg for t, mm for m)
MAX_PAYLOAD_KG = 1e5
MAX_CENTER_OF_MASS_MM = 1e5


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
        """Parse ``{"mass_kg", "center_of_mass_mm": [3]}``.

        Raises:
            InputError: naming the field, with the unit.
        """
        if not isinstance(doc, dict):
            raise InputError(field_name, "expected {mass_kg, center_of_mass_mm: [x, y, z] in the platform frame}")
        fields = ("mass_kg", "center_of_mass_mm")
        extra = set(doc) - set(fields)
        if extra:
            raise InputError(field_name, unknown_fields(extra, fields))
        mass = doc.get("mass_kg")
        if isinstance(mass, bool) or not isinstance(mass, int | float) or not 0 < mass <= MAX_PAYLOAD_KG:
            raise InputError(f"{field_name}.mass_kg", f"expected a mass in (0, {MAX_PAYLOAD_KG:g}] kg, got {mass!r}")
        try:
            com = np.asarray(doc.get("center_of_mass_mm"), dtype=float)
        except (TypeError, ValueError):
            com = np.full(1, np.nan)
        if com.shape != (3,) or not np.all(np.isfinite(com)) or np.abs(com).max() > MAX_CENTER_OF_MASS_MM:
            raise InputError(
                f"{field_name}.center_of_mass_mm",
                f"expected [x, y, z] in mm in the platform frame (each within {MAX_CENTER_OF_MASS_MM:g})",
            )
        return cls(float(mass), com)
