"""Operating conditions (elevation, temperature) and the leg-length terms that follow them.

A sample's conditions are ``[elevation_deg, temperature_c]``; (N, 2) arrays hold
them per sample. Two condition terms are modelled, per leg i (docs/conditions.md):

* ``gravity``: ``a_i (cos el - cos el_ref) + b_i (sin el - sin el_ref)`` (mm): the span of
  {cos el, sin el}, so that a static offset stays in ``dl_i``;
* ``thermal``: ``alpha_i (T - T_ref) |L_i|`` (mm): linear expansion of the leg of
  geometric length ``|L_i|``, ``alpha_i`` in 1/K.

Both change the physical leg for a given command, like ``dl_i``: the machine's
geometric length is ``|L_i| = offset_i + dl_i + s_i l_i + gravity_i + thermal_i``,
so the command of a pose is ``l_i = (|L_i| (1 - alpha_i dT) - offset_i - dl_i - gravity_i) / s_i``.
The reference conditions (``el_ref``, ``T_ref``; the mean of the data by default)
are where the terms vanish: a model without conditions commands there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinematics.errors import InputError, unknown_fields
from kinematics.geometry import Geometry

TERMS = ("gravity", "thermal")
CONDITION_FIELDS = ("elevation_deg", "temperature_c")
# Physical ranges, not tuned to any actuator: an elevation axis turns through at most
# -90..180 deg, and no observatory runs below -100 C or above 100 C (288 would be Kelvin).
ELEVATION_RANGE_DEG = (-90.0, 180.0)
TEMPERATURE_RANGE_C = (-100.0, 100.0)
STEEL_EXPANSION_PER_K = 1.2e-5


def parse_conditions(value: Any, field_name: str) -> np.ndarray:
    """``{"elevation_deg": float, "temperature_c": float}`` -> (2,) array (deg, C).

    Raises:
        InputError: naming the field, with the unit and the accepted range.
    """
    if not isinstance(value, dict):
        raise InputError(field_name, "expected {elevation_deg, temperature_c} (deg, degrees Celsius)")
    extra = set(value) - set(CONDITION_FIELDS)
    if extra:
        raise InputError(field_name, unknown_fields(extra, CONDITION_FIELDS))
    out = np.empty(2)
    for k, (key, unit, (low, high)) in enumerate(
        (
            ("elevation_deg", "deg", ELEVATION_RANGE_DEG),
            ("temperature_c", "degrees Celsius", TEMPERATURE_RANGE_C),
        )
    ):
        if key not in value:
            raise InputError(f"{field_name}.{key}", f"required: a number in {unit}")
        v = value[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InputError(f"{field_name}.{key}", f"expected a finite number in {unit}, got {v!r}")
        if not low <= v <= high:
            hint = " (is it in Kelvin?)" if key == "temperature_c" and v > high else ""
            raise InputError(f"{field_name}.{key}", f"must be in [{low:g}, {high:g}] {unit}, got {v:g}{hint}")
        out[k] = float(v)
    return out


def conditions_to_dict(conditions: np.ndarray) -> dict[str, float]:
    """(2,) conditions -> their JSON object."""
    return {"elevation_deg": float(conditions[0]), "temperature_c": float(conditions[1])}


def range_to_dict(data_range: np.ndarray) -> dict[str, list[float]]:
    """(2, 2) [[el min, el max], [T min, T max]] -> its JSON object (deg, C)."""
    return {"elevation_deg": data_range[0].tolist(), "temperature_c": data_range[1].tolist()}


def range_from_dict(doc: dict) -> np.ndarray:
    """The inverse of :func:`range_to_dict`; ValueError (or KeyError, TypeError) when malformed."""
    data_range = np.array([doc["elevation_deg"], doc["temperature_c"]], dtype=float)
    if data_range.shape != (2, 2):
        raise ValueError("range: expected [min, max] per condition")
    return data_range


def condition_features(conditions: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N, 3) ``[cos el - cos el_ref, sin el - sin el_ref, T - T_ref]`` of (N, 2) conditions (deg, C)."""
    el, el_ref = np.deg2rad(conditions[:, 0]), np.deg2rad(reference[0])
    return np.stack([np.cos(el) - np.cos(el_ref), np.sin(el) - np.sin(el_ref), conditions[:, 1] - reference[1]], axis=1)


@dataclass(frozen=True)
class ConditionTerms:
    """The condition terms of a model (docs/conditions.md).

    Attributes:
        reference: (2,) reference conditions [elevation deg, temperature C], where the terms vanish.
        gravity: (6, 2) ``[a_i, b_i]`` mm, or None (no gravity term).
        thermal: (6,) ``alpha_i`` 1/K, or None (no thermal term).
        data_range: (2, 2) [[el min, el max], [T min, T max]] the terms were calibrated over, or None.
    """

    reference: np.ndarray
    gravity: np.ndarray | None = None
    thermal: np.ndarray | None = None
    data_range: np.ndarray | None = None

    def extrapolated(self, conditions: np.ndarray) -> bool:
        """Whether any of (N, 2) conditions lies outside the calibrated range (False when it is unknown)."""
        if self.data_range is None:
            return False
        c = np.atleast_2d(conditions)
        return bool(np.any((c < self.data_range[:, 0] - 1e-9) | (c > self.data_range[:, 1] + 1e-9)))

    @property
    def terms(self) -> tuple[str, ...]:
        """The terms present, in :data:`TERMS` order."""
        return tuple(t for t, v in (("gravity", self.gravity), ("thermal", self.thermal)) if v is not None)

    def broadcast(self, conditions: np.ndarray | None, n: int) -> np.ndarray:
        """(n, 2) conditions: the given ones (one row or n), or the reference where None."""
        if conditions is None:
            return np.tile(self.reference, (n, 1))
        c = np.atleast_2d(np.asarray(conditions, dtype=float))
        return np.tile(c, (n, 1)) if c.shape[0] == 1 else c

    def length_changes(self, conditions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gravity offsets (N, 6) mm and thermal factors ``alpha_i dT`` (N, 6) at (N, 2) conditions."""
        f = condition_features(conditions, self.reference)
        n = conditions.shape[0]
        offsets = np.zeros((n, 6))
        if self.gravity is not None:
            offsets = f[:, :1] * self.gravity[:, 0] + f[:, 1:2] * self.gravity[:, 1]
        factors = np.zeros((n, 6)) if self.thermal is None else f[:, 2:3] * self.thermal
        return offsets, factors

    def commands_from_static(self, geometry: Geometry, static: np.ndarray, conditions: np.ndarray) -> np.ndarray:
        """(N, 6) commands at ``conditions`` of the static model's commands ``static`` (N, 6) mm."""
        norm = geometry.length_offsets + geometry.length_scales * static
        offsets, factors = self.length_changes(conditions)
        return (norm * (1.0 - factors) - geometry.length_offsets - offsets) / geometry.length_scales

    def static_from_commands(self, geometry: Geometry, commands: np.ndarray, conditions: np.ndarray) -> np.ndarray:
        """(N, 6) the static model's commands equivalent to ``commands`` (N, 6) mm at ``conditions``."""
        offsets, factors = self.length_changes(conditions)
        norm = (geometry.length_offsets + offsets + geometry.length_scales * commands) / (1.0 - factors)
        return (norm - geometry.length_offsets) / geometry.length_scales

    def to_dict(self) -> dict[str, Any]:
        """JSON form (mm, 1/K)."""
        doc: dict[str, Any] = {"reference": conditions_to_dict(self.reference)}
        if self.gravity is not None:
            doc["gravity_mm"] = {"a": self.gravity[:, 0].tolist(), "b": self.gravity[:, 1].tolist()}
        if self.thermal is not None:
            doc["thermal_per_k"] = self.thermal.tolist()
        if self.data_range is not None:
            doc["range"] = range_to_dict(self.data_range)
        return doc

    @classmethod
    def from_dict(cls, doc: Any, field_name: str = "condition_terms") -> ConditionTerms:
        """Read :meth:`to_dict`'s form."""
        if not isinstance(doc, dict) or "reference" not in doc:
            raise InputError(field_name, "expected {reference, gravity_mm?, thermal_per_k?}")
        reference = parse_conditions(doc["reference"], f"{field_name}.reference")
        gravity = thermal = None
        try:
            if doc.get("gravity_mm") is not None:
                gravity = np.stack([np.asarray(doc["gravity_mm"][k], dtype=float) for k in "ab"], axis=1)
                if gravity.shape != (6, 2):
                    raise ValueError
            if doc.get("thermal_per_k") is not None:
                thermal = np.asarray(doc["thermal_per_k"], dtype=float)
                if thermal.shape != (6,):
                    raise ValueError
            data_range = None if doc.get("range") is None else range_from_dict(doc["range"])
        except (KeyError, TypeError, ValueError):
            raise InputError(
                field_name, "gravity_mm needs a and b (6 numbers each, mm), thermal_per_k 6 numbers (1/K)"
            ) from None
        return cls(reference, gravity, thermal, data_range)
