"""Operating conditions (elevation, temperature) and the leg-length terms that follow them.

A sample's conditions are ``[elevation_deg, temperature_c]``; (N, 2) arrays hold
them per sample. Two condition terms are modelled, per leg i (docs/conditions.md):

* ``gravity``: ``a_i (cos el - cos el_ref) + b_i (sin el - sin el_ref)`` (mm): the span of
  {cos el, sin el}, so that a static offset stays in ``dl_i``;
* ``gravity-statics`` (with ``gravity``): ``f_i(q, el) . s_i`` (mm), the change of leg i's sag with the
  pose: the payload's weight carried by the six legs (the platform's statics,
  :func:`kinematics.statics.statics_features`, zero at home) times the leg's compliance;
* ``thermal``: ``alpha_i (T - T_ref) |L_i|`` (mm): linear expansion of the leg of
  geometric length ``|L_i|``, ``alpha_i`` in 1/K;
* ``thermal-plates`` (with ``thermal``): the base and platform rings expand, their joints scaled by
  ``1 + beta_base (T - T_ref)`` and ``1 + beta_platform (T - T_ref)`` about their frames' origins (two
  coefficients shared by the legs, 1/K; :func:`plate_features`).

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
from kinematics.forward import forward_kinematics
from kinematics.geometry import N_LEGS, Geometry
from kinematics.inverse import leg_vectors
from kinematics.parameters import LEG_TERMS
from kinematics.rotations import rpy_to_matrix
from kinematics.statics import N_STATICS, statics_features

TERMS = ("gravity", "gravity-statics", "thermal", "thermal-plates")
# the pose-dependent terms refine a base term and come with it: the statics are the pose dependence of the
# per-leg curve, the rings expand alongside the legs
BASE_TERM = {"gravity-statics": "gravity", "thermal-plates": "thermal"}


# every term a model can carry: the condition terms, then the leg terms (no conditions needed)
MODEL_TERMS = TERMS + LEG_TERMS


def with_base_terms(terms) -> list[str]:
    """``terms`` (names of :data:`MODEL_TERMS`) with the base term of each refinement (:data:`BASE_TERM`), in
    MODEL_TERMS order."""
    wanted = set(terms) | {BASE_TERM[t] for t in terms if t in BASE_TERM}
    return [t for t in MODEL_TERMS if t in wanted]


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


STATICS_KEYS = ("w", "x", "y", "z")  # gravity_statics_mm: weight and first moment (per metre) columns
POSE_TERM_ROUNDS = 2  # fixed-point rounds of the pose-dependent terms' poses: ~1e-6 of the terms remains
N_SAMPLE_FEATURES = 3  # cos el, sin el, T (each less its reference value)
N_PLATES = 2  # the thermal-plates term's coefficients: base ring, platform ring
N_LEG_FEATURES = N_STATICS + N_PLATES  # per leg and sample: the pose-dependent terms' features


def plate_features(geometry: Geometry, poses: np.ndarray, dT: np.ndarray) -> np.ndarray:
    """(N, 6, 2) ``dT [u_i . b_i, -u_i . R p_i]`` (mm K): minus the change of leg i's geometric length per unit
    expansion coefficient of the base and platform rings (joints scaled about their frames' origins).

    First order in ``beta dT`` (the second order is ``(beta dT r)^2 / |L|``, ~1e-5 mm for 20 ppm/K, 10 K and
    1 m rings). Args: geometry (the nominal in calibration), poses (N, 6; mm, rad), dT (N,) K.
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    L = leg_vectors(geometry, q)
    u = L / np.linalg.norm(L, axis=-1, keepdims=True)
    platform = np.einsum("njk,ik->nij", rpy_to_matrix(q[:, 3:]), geometry.platform_joints)
    base = np.einsum("nik,ik->ni", u, geometry.base_joints)
    return np.asarray(dT, dtype=float)[:, None, None] * np.stack([base, -np.sum(u * platform, axis=-1)], axis=-1)


def condition_features(
    conditions: np.ndarray, reference: np.ndarray, geometry: Geometry | None = None, poses: np.ndarray | None = None
) -> np.ndarray:
    """(N, 3) ``[cos el - cos el_ref, sin el - sin el_ref, T - T_ref]`` of (N, 2) conditions (deg, C).

    With ``geometry`` and ``poses`` (N, 6; mm, rad) also the pose-dependent terms' features: (N, 3 + 36), the
    (N, 6, 6) per-leg :func:`kinematics.statics.statics_features` and :func:`plate_features` flattened after
    the three (:func:`leg_features`).
    """
    el, el_ref = np.deg2rad(conditions[:, 0]), np.deg2rad(reference[0])
    f = np.stack([np.cos(el) - np.cos(el_ref), np.sin(el) - np.sin(el_ref), conditions[:, 1] - reference[1]], axis=1)
    if poses is None:
        return f
    statics = statics_features(geometry, poses, conditions[:, 0])
    plates = plate_features(geometry, poses, f[:, 2])
    return np.concatenate([f, np.concatenate([statics, plates], axis=2).reshape(f.shape[0], -1)], axis=1)


def leg_features(features: np.ndarray) -> np.ndarray:
    """(..., 6, 6) the pose-dependent features of (..., 3 + 36) condition features: per leg the four
    ``gravity-statics`` columns, then the two ``thermal-plates`` columns.

    Raises:
        ValueError: when the features were computed without poses.
    """
    if features.shape[-1] != N_SAMPLE_FEATURES + N_LEGS * N_LEG_FEATURES:
        raise ValueError("features: the gravity-statics and thermal-plates terms need features at the poses")
    return features[..., N_SAMPLE_FEATURES:].reshape(*features.shape[:-1], N_LEGS, N_LEG_FEATURES)


@dataclass(frozen=True)
class ConditionTerms:
    """The condition terms of a model (docs/conditions.md).

    Attributes:
        reference: (2,) reference conditions [elevation deg, temperature C], where the terms vanish.
        gravity: (6, 2) ``[a_i, b_i]`` mm, or None (no gravity term).
        thermal: (6,) ``alpha_i`` 1/K, or None (no thermal term).
        data_range: (2, 2) [[el min, el max], [T min, T max]] the terms were calibrated over, or None.
        statics: (6, 4) ``s_i`` mm of the ``gravity-statics`` term, or None.
        plates: (2,) ``[beta_base, beta_platform]`` 1/K of the ``thermal-plates`` term, or None.
    """

    reference: np.ndarray
    gravity: np.ndarray | None = None
    thermal: np.ndarray | None = None
    data_range: np.ndarray | None = None
    statics: np.ndarray | None = None
    plates: np.ndarray | None = None

    @property
    def pose_dependent(self) -> bool:
        """Whether a term depends on the pose (``gravity-statics``, ``thermal-plates``)."""
        return self.statics is not None or self.plates is not None

    def extrapolated(self, conditions: np.ndarray) -> bool:
        """Whether any of (N, 2) conditions lies outside the calibrated range (False when it is unknown)."""
        if self.data_range is None:
            return False
        c = np.atleast_2d(conditions)
        return bool(np.any((c < self.data_range[:, 0] - 1e-9) | (c > self.data_range[:, 1] + 1e-9)))

    @property
    def terms(self) -> tuple[str, ...]:
        """The terms present, in :data:`TERMS` order."""
        present = (
            ("gravity", self.gravity),
            ("gravity-statics", self.statics),
            ("thermal", self.thermal),
            ("thermal-plates", self.plates),
        )
        return tuple(t for t, v in present if v is not None)

    def broadcast(self, conditions: np.ndarray | None, n: int) -> np.ndarray:
        """(n, 2) conditions: the given ones (one row or n), or the reference where None."""
        if conditions is None:
            return np.tile(self.reference, (n, 1))
        c = np.atleast_2d(np.asarray(conditions, dtype=float))
        return np.tile(c, (n, 1)) if c.shape[0] == 1 else c

    def length_changes(
        self, conditions: np.ndarray, geometry: Geometry | None = None, poses: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gravity offsets (N, 6) mm and thermal factors ``alpha_i dT`` (N, 6) at (N, 2) conditions.

        The pose-dependent terms need the ``geometry`` and the ``poses`` (N, 6; mm, rad) they are taken at.
        """
        if self.pose_dependent and (poses is None or geometry is None):
            raise ValueError("poses: the gravity-statics and thermal-plates terms depend on the pose")
        f = condition_features(conditions, self.reference, geometry, poses if self.pose_dependent else None)
        n = conditions.shape[0]
        offsets = np.zeros((n, 6))
        if self.gravity is not None:
            offsets = f[:, :1] * self.gravity[:, 0] + f[:, 1:2] * self.gravity[:, 1]
        if self.statics is not None:
            offsets = offsets + np.einsum("nij,ij->ni", leg_features(f)[..., :N_STATICS], self.statics)
        if self.plates is not None:
            offsets = offsets + leg_features(f)[..., N_STATICS:] @ self.plates
        factors = np.zeros((n, 6)) if self.thermal is None else f[:, 2:3] * self.thermal
        return offsets, factors

    def commands_from_static(
        self, geometry: Geometry, static: np.ndarray, conditions: np.ndarray, poses: np.ndarray | None = None
    ) -> np.ndarray:
        """(N, 6) commands at ``conditions`` of the static model's commands ``static`` (N, 6) mm.

        ``poses`` (N, 6): where ``static`` puts the platform (computed by forward kinematics when the
        pose-dependent terms need them and they are not given).
        """
        if self.pose_dependent and poses is None:
            poses = _forward(geometry, static)
        norm = geometry.length_offsets + geometry.length_scales * static
        offsets, factors = self.length_changes(conditions, geometry, poses)
        return (norm * (1.0 - factors) - geometry.length_offsets - offsets) / geometry.length_scales

    def static_from_commands(
        self, geometry: Geometry, commands: np.ndarray, conditions: np.ndarray, poses: np.ndarray | None = None
    ) -> np.ndarray:
        """(N, 6) the static model's commands equivalent to ``commands`` (N, 6) mm at ``conditions``.

        ``poses`` (N, 6): where the commands put the platform; with a pose-dependent term and none given, found
        by forward kinematics from the commands without those terms, then again with the terms at the poses
        found (a fixed point: each round shrinks the error by the features' change per mm, ~1e-3).
        """
        if self.pose_dependent and poses is None:
            without = ConditionTerms(self.reference, self.gravity, self.thermal)  # the pose-independent terms
            poses = _forward(geometry, without.static_from_commands(geometry, commands, conditions))
            for _ in range(POSE_TERM_ROUNDS):
                poses = _forward(geometry, self.static_from_commands(geometry, commands, conditions, poses), poses)
        offsets, factors = self.length_changes(conditions, geometry, poses)
        norm = (geometry.length_offsets + offsets + geometry.length_scales * commands) / (1.0 - factors)
        return (norm - geometry.length_offsets) / geometry.length_scales

    def to_dict(self) -> dict[str, Any]:
        """JSON form (mm, 1/K)."""
        doc: dict[str, Any] = {"reference": conditions_to_dict(self.reference)}
        if self.gravity is not None:
            doc["gravity_mm"] = {"a": self.gravity[:, 0].tolist(), "b": self.gravity[:, 1].tolist()}
        if self.statics is not None:
            doc["gravity_statics_mm"] = {k: self.statics[:, j].tolist() for j, k in enumerate(STATICS_KEYS)}
        if self.thermal is not None:
            doc["thermal_per_k"] = self.thermal.tolist()
        if self.plates is not None:
            doc["thermal_plates_per_k"] = {"base": float(self.plates[0]), "platform": float(self.plates[1])}
        if self.data_range is not None:
            doc["range"] = range_to_dict(self.data_range)
        return doc

    @classmethod
    def from_dict(cls, doc: Any, field_name: str = "condition_terms") -> ConditionTerms:
        """Read :meth:`to_dict`'s form."""
        if not isinstance(doc, dict) or "reference" not in doc:
            raise InputError(
                field_name,
                "expected {reference, gravity_mm?, gravity_statics_mm?, thermal_per_k?, thermal_plates_per_k?}",
            )
        reference = parse_conditions(doc["reference"], f"{field_name}.reference")
        gravity = thermal = statics = plates = None
        try:
            if doc.get("gravity_mm") is not None:
                gravity = np.stack([np.asarray(doc["gravity_mm"][k], dtype=float) for k in "ab"], axis=1)
                if gravity.shape != (6, 2):
                    raise ValueError
            if doc.get("thermal_per_k") is not None:
                thermal = np.asarray(doc["thermal_per_k"], dtype=float)
                if thermal.shape != (6,):
                    raise ValueError
            if doc.get("gravity_statics_mm") is not None:
                statics = np.stack([np.asarray(doc["gravity_statics_mm"][k], dtype=float) for k in STATICS_KEYS], 1)
                if statics.shape != (6, N_STATICS) or gravity is None:
                    raise ValueError
            if doc.get("thermal_plates_per_k") is not None:
                plates = np.array([float(doc["thermal_plates_per_k"][k]) for k in ("base", "platform")])
                if thermal is None:
                    raise ValueError
            data_range = None if doc.get("range") is None else range_from_dict(doc["range"])
        except (KeyError, TypeError, ValueError):
            raise InputError(
                field_name,
                "gravity_mm needs a and b (6 numbers each, mm), gravity_statics_mm (with gravity_mm) w, x, y and z "
                "(6 numbers each, mm), thermal_per_k 6 numbers (1/K), thermal_plates_per_k (with thermal_per_k) base "
                "and platform (1/K)",
            ) from None
        return cls(reference, gravity, thermal, data_range, statics, plates)


def _forward(geometry: Geometry, static: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
    """(N, 6) poses the static model's commands (N, 6) put the platform at (forward kinematics from ``initial``,
    default home)."""
    return forward_kinematics(geometry, static, initial=initial).poses
