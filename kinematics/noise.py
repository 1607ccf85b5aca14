"""The declared 1-sigma measurement noise of a session (the ``noise`` block, mm and deg)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from kinematics.errors import InputError, validated

# Declared noise below a nanometre (a micro-degree) is a typo or a unit mistake; learned ones may be lower.
MIN_SIGMA = 1e-6  # mm or deg
# beyond these no instrument measures a subreflector: a unit mistake or a typo (mm, deg)
MAX_POSITION_SIGMA_MM, MAX_ORIENTATION_SIGMA_DEG, MAX_LEG_SIGMA_MM = 1e3, 90.0, 1e3


def _declared(unit: str, high: float, zero_allowed: bool = False):
    """The check of one declared 1-sigma (``unit``, at most ``high``; 0 when ``zero_allowed``): the value, or
    ValueError with the sentence every front end shows."""

    def check(value: float) -> float:
        if not (np.isfinite(value) and (MIN_SIGMA <= value <= high or (zero_allowed and value == 0))):
            zero = "0 or " if zero_allowed else ""
            raise ValueError(f"must be {zero}a 1-sigma value in [{MIN_SIGMA:g}, {high:g}] {unit}, got {value}")
        return value

    return check


_CHECKS = {
    "position_mm": _declared("mm", MAX_POSITION_SIGMA_MM),
    "orientation_deg": _declared("deg", MAX_ORIENTATION_SIGMA_DEG),
    "leg_length_mm": _declared("mm", MAX_LEG_SIGMA_MM, zero_allowed=True),
}


def _sigma(name: str, high: float, low: float = MIN_SIGMA) -> Any:
    """A declared 1-sigma field's type: its bounds in the JSON schema, its check (:data:`_CHECKS`) as validator."""
    return Annotated[float, AfterValidator(_CHECKS[name]), Field(json_schema_extra={"minimum": low, "maximum": high})]


class NoiseDoc(BaseModel):
    """The ``noise`` block of a Session, a campaign or a design: 1-sigma measurement noise (mm, deg). Its one
    definition: :meth:`Noise.from_dict` reads through it and the REST schemas use it (OpenAPI included)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    position_mm: _sigma("position_mm", MAX_POSITION_SIGMA_MM) = Field(
        examples=[0.0167], description="per position component, mm"
    )
    orientation_deg: _sigma("orientation_deg", MAX_ORIENTATION_SIGMA_DEG) = Field(
        examples=[0.00167], description="per Euler angle, deg"
    )
    leg_length_mm: _sigma("leg_length_mm", MAX_LEG_SIGMA_MM, low=0.0) = Field(
        0.0, description="per leg reading, mm; 0: exact commands"
    )
    instrument_trusted: bool = Field(
        False, description="the pose noise is the instrument's own spec: scatter beyond it is the machine's"
    )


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
        for name, check in _CHECKS.items():  # the document's checks (NoiseDoc), for a Noise built in code
            try:
                check(float(getattr(self, name)))
            except ValueError as exc:
                raise InputError(f"noise.{name}", str(exc)) from None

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
        """Read the ``noise`` block (:class:`NoiseDoc`).

        Raises:
            InputError: naming the field (``noise.position_mm``), unknown fields listed with the known ones.
        """
        if not isinstance(doc, dict):
            raise InputError("noise", "expected an object {position_mm, orientation_deg, leg_length_mm}")
        block = validated(NoiseDoc, doc, "noise", list(NoiseDoc.model_fields))
        return cls(block.position_mm, block.orientation_deg, block.leg_length_mm, block.instrument_trusted)


def number(value: Any, field_name: str) -> float:
    """A JSON number as a float, refused naming ``field_name`` when it is not one (booleans included)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(field_name, f"expected a number, got {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:
        raise InputError(field_name, "the number is too large") from None
