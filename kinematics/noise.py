"""The declared 1-sigma measurement noise of a session (the ``noise`` block, mm and deg)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinematics.errors import InputError, unknown_fields

# Declared noise below a nanometre (a micro-degree) is a typo or a unit mistake; learned ones may be lower.
MIN_SIGMA = 1e-6  # mm or deg


@dataclass(frozen=True)
class Noise:
    """1-sigma measurement noise.

    Attributes:
        position_mm: per position component of the measured pose, mm.
        orientation_deg: per Euler angle of the measured pose, deg.
        leg_length_mm: per leg-length reading (encoder), mm; 0 = exact commands.
        instrument_trusted: the declared pose noise is the instrument's own specification: scatter beyond it is
            the machine's (an unmodelled leg error a command carries too), not the instrument's.
    """

    position_mm: float
    orientation_deg: float
    leg_length_mm: float = 0.0
    instrument_trusted: bool = False

    def __post_init__(self) -> None:
        # beyond these bounds no instrument measures a subreflector: a unit mistake or a typo
        for name, unit, high in (("position_mm", "mm", 1e3), ("orientation_deg", "deg", 90.0)):
            value = getattr(self, name)
            if not np.isfinite(value) or not MIN_SIGMA <= value <= high:
                raise InputError(
                    f"noise.{name}", f"must be a 1-sigma value in [{MIN_SIGMA:g}, {high:g}] {unit}, got {value}"
                )
        if not np.isfinite(self.leg_length_mm) or not (
            self.leg_length_mm == 0 or MIN_SIGMA <= self.leg_length_mm <= 1e3
        ):
            raise InputError(
                "noise.leg_length_mm",
                f"must be 0 or a 1-sigma value in [{MIN_SIGMA:g}, 1000] mm, got {self.leg_length_mm}",
            )

    @classmethod
    def estimate(cls, position_mm: float, orientation_deg: float, leg_length_mm: float = 0.0) -> Noise:
        """A noise learned from the data: positive finite sigmas, without the declared-input ranges (a learned
        sigma may be a hundredth of a declared one at ``MIN_SIGMA``)."""
        values = (float(position_mm), float(orientation_deg), float(leg_length_mm))
        if not (all(np.isfinite(values)) and values[0] > 0 and values[1] > 0 and values[2] >= 0):
            raise ValueError(f"learned noise must be positive and finite, got {values}")
        out = object.__new__(cls)
        for name, value in zip(("position_mm", "orientation_deg", "leg_length_mm"), values, strict=True):
            object.__setattr__(out, name, value)
        return out

    @property
    def pose_sigmas(self) -> np.ndarray:
        """(6,) pose sigmas [mm, mm, mm, rad, rad, rad]."""
        return np.array([self.position_mm] * 3 + [np.deg2rad(self.orientation_deg)] * 3)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (mm, deg)."""
        doc: dict[str, Any] = {
            "position_mm": self.position_mm,
            "orientation_deg": self.orientation_deg,
            "leg_length_mm": self.leg_length_mm,
        }
        if self.instrument_trusted:
            doc["instrument_trusted"] = True
        return doc

    @classmethod
    def from_dict(cls, doc: Any) -> Noise:
        """Parse the ``noise`` block; unknown fields are rejected."""
        if not isinstance(doc, dict):
            raise InputError("noise", "expected an object {position_mm, orientation_deg, leg_length_mm}")
        allowed = {"position_mm", "orientation_deg", "leg_length_mm"}
        extra = set(doc) - allowed - {"instrument_trusted"}
        if extra:
            raise InputError("noise", unknown_fields(extra, {*allowed, "instrument_trusted"}))
        values: dict[str, Any] = {}
        trusted = doc.get("instrument_trusted", False)
        if not isinstance(trusted, bool):
            raise InputError("noise.instrument_trusted", f"expected true or false, got {trusted!r}")
        if trusted:
            values["instrument_trusted"] = True
        for key in allowed:
            if key not in doc:
                if key == "leg_length_mm":
                    continue
                unit = "mm" if key.endswith("_mm") else "deg"
                raise InputError(f"noise.{key}", f"required 1-sigma value in {unit} is missing")
            values[key] = number(doc[key], f"noise.{key}")
        return cls(**values)


def number(value: Any, field_name: str) -> float:
    """A JSON number as a float, refused naming ``field_name`` when it is not one (booleans included)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(field_name, f"expected a number, got {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:
        raise InputError(field_name, "the number is too large") from None
