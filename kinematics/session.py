"""A measurement session: the parsed, validated form of the Session document.

JSON units are mm and deg (docs/formats.md); the parsed arrays hold poses in
mm and rad. Every error names the JSON field and, for samples, the index.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinematics.conditions import conditions_to_dict, parse_conditions
from kinematics.errors import InputError, unknown_fields
from kinematics.geometry import N_LEGS, Geometry
from kinematics.noise import Noise, number
from kinematics.plausible import check_physical, checked_metadata
from kinematics.rotations import matrix_to_rpy, poses_rad_to_deg, quaternion_to_matrix


def _vector(value: Any, n: int, field_name: str, unit: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        got = f"{len(value)} values" if isinstance(value, (list, tuple)) else type(value).__name__
        raise InputError(field_name, f"expected {n} numbers in {unit}, got {got}")
    out = np.empty(n)
    for k, v in enumerate(value):
        out[k] = number(v, f"{field_name}[{k}]")
    if not np.all(np.isfinite(out)):
        raise InputError(field_name, f"values must be finite ({unit}); found NaN or inf")
    return out


def parse_pose(value: Any, field_name: str) -> np.ndarray:
    """Parse one pose into (6,) [x, y, z (mm), roll, pitch, yaw (rad)].

    Accepted forms: ``[x, y, z, roll, pitch, yaw]`` (mm, deg);
    ``{"position": [x, y, z], "quaternion": {"x", "y", "z", "w"}}``;
    ``{"position": [x, y, z], "rotation": [[3] x 3]}``.
    """
    if isinstance(value, (list, tuple)):
        q = _vector(value, 6, field_name, "[mm, mm, mm, deg, deg, deg]")
        q[3:] = np.deg2rad(q[3:])
        return q
    if not isinstance(value, dict):
        raise InputError(field_name, "expected [x, y, z, roll, pitch, yaw] in mm and deg")
    extra = set(value) - {"position", "quaternion", "rotation"}
    if extra or "position" not in value or ("quaternion" in value) == ("rotation" in value):
        raise InputError(
            field_name, "expected {position: [x,y,z] mm, quaternion: {x,y,z,w}} or {position, rotation: 3x3}"
        )
    t = _vector(value["position"], 3, f"{field_name}.position", "mm")
    if "quaternion" in value:
        quat = value["quaternion"]
        if not isinstance(quat, dict) or set(quat) != {"x", "y", "z", "w"}:
            raise InputError(f"{field_name}.quaternion", "expected an object with keys x, y, z, w")
        xyzw = np.array([number(quat[k], f"{field_name}.quaternion.{k}") for k in "xyzw"])
        norm = np.linalg.norm(xyzw)
        if not np.isfinite(norm) or abs(norm - 1.0) > 1e-3:
            raise InputError(f"{field_name}.quaternion", f"must be a unit quaternion, norm is {norm:.6g}")
        R = quaternion_to_matrix(xyzw / norm)
    else:
        rows = value["rotation"]
        if not isinstance(rows, (list, tuple)) or len(rows) != 3:
            raise InputError(f"{field_name}.rotation", "expected a 3x3 rotation matrix")
        R = np.stack([_vector(r, 3, f"{field_name}.rotation[{k}]", "1") for k, r in enumerate(rows)])
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise InputError(f"{field_name}.rotation", "is not a proper rotation matrix (R^T R != I)")
    return np.concatenate([t, matrix_to_rpy(R)])


LEG_UNITS = ("mm", "rev", "count")
# Declared instrument errors the data cannot reveal: (unit, largest plausible 1-sigma value). A scale error of 1 %
# or a drift of a metre is no instrument a subreflector is measured with.
UNSEEN_FIELDS = {"tracker_scale_ppm": ("ppm", 1e4), "tracker_drift_mm": ("mm", 1e3)}
FRAMES = ("base", "tracker")


def parse_leg_units(block: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The session-level ``legs`` block: readings in encoder units -> mm.

    ``{"unit": "mm" | "rev" | "count", "scale_mm_per_unit": [6], "zero_mm": [6]}``;
    ``length_mm = zero_mm + scale_mm_per_unit * reading``. Returns (scale, zero),
    or (None, None) when readings are already mm.
    """
    if block is None:
        return None, None
    if not isinstance(block, dict):
        raise InputError("legs", "expected {unit, scale_mm_per_unit, zero_mm}")
    extra = set(block) - {"unit", "scale_mm_per_unit", "zero_mm"}
    if extra:
        raise InputError("legs", unknown_fields(extra, ("scale_mm_per_unit", "unit", "zero_mm")))
    unit = block.get("unit", "mm")
    if unit not in LEG_UNITS:
        raise InputError("legs.unit", f"unknown unit {unit!r}; known {list(LEG_UNITS)}")
    default_scale = [1.0] * N_LEGS if unit == "mm" else None
    if "scale_mm_per_unit" not in block and default_scale is None:
        raise InputError("legs.scale_mm_per_unit", f"required for unit {unit!r}: 6 values in mm per {unit}")
    scale = _vector(block.get("scale_mm_per_unit", default_scale), N_LEGS, "legs.scale_mm_per_unit", f"mm per {unit}")
    if np.any(scale == 0):
        raise InputError("legs.scale_mm_per_unit", "must be non-zero")
    zero = _vector(block.get("zero_mm", [0.0] * N_LEGS), N_LEGS, "legs.zero_mm", "mm")
    return scale, zero


def _plain_rows(rows: list, n: int) -> np.ndarray | None:
    """(N, n) floats of rows that are lists of n plain numbers, or None (then the checked path says why)."""
    for row in rows:
        if type(row) is not list or len(row) != n:
            return None
        for v in row:
            if type(v) is not float and type(v) is not int:
                return None
    try:
        out = np.array(rows, dtype=float)
    except (OverflowError, ValueError):
        return None
    return out if np.all(np.isfinite(out)) else None


def _fast_samples(
    samples: list, scale: np.ndarray | None, zero: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised parse of the common case (plain lists, Euler poses); None when any sample needs a closer look."""
    if not all(type(s) is dict and len(s) == 2 and "leg_lengths" in s and "pose" in s for s in samples):
        return None
    legs = _plain_rows([s["leg_lengths"] for s in samples], N_LEGS)
    poses = _plain_rows([s["pose"] for s in samples], 6)
    if legs is None or poses is None:
        return None
    if scale is not None:
        legs = zero + scale * legs
    if not np.all(np.isfinite(legs)) or np.any(legs <= 0):
        return None
    poses[:, 3:] = np.deg2rad(poses[:, 3:])
    return legs, poses


def _checked_samples(
    samples: list, scale: np.ndarray | None, zero: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample by sample, raising InputError naming the sample and field; conditions NaN where not given."""
    legs = np.empty((len(samples), N_LEGS))
    poses = np.empty((len(samples), 6))
    conditions = np.full((len(samples), 2), np.nan)
    for k, sample in enumerate(samples):
        where = f"samples[{k}]"
        if not isinstance(sample, dict):
            raise InputError(where, "expected an object {leg_lengths, pose}")
        extra = set(sample) - {"leg_lengths", "pose", "conditions"}
        if extra:
            raise InputError(where, unknown_fields(extra, ("conditions", "leg_lengths", "pose")))
        if "conditions" in sample:
            conditions[k] = parse_conditions(sample["conditions"], f"{where}.conditions")
        for key in ("leg_lengths", "pose"):
            if key not in sample:
                raise InputError(f"{where}.{key}", "required field is missing")
        unit = "mm" if scale is None else "encoder units of the legs block"
        legs[k] = _vector(sample["leg_lengths"], N_LEGS, f"{where}.leg_lengths", unit)
        if scale is not None:
            with np.errstate(over="ignore", invalid="ignore"):
                legs[k] = zero + scale * legs[k]
            if not np.all(np.isfinite(legs[k])):
                raise InputError(f"{where}.leg_lengths", "not finite after the legs block's unit conversion (mm)")
        if np.any(legs[k] <= 0):
            raise InputError(f"{where}.leg_lengths", "leg lengths must be positive (mm, after unit conversion)")
        poses[k] = parse_pose(sample["pose"], f"{where}.pose")
    return legs, poses, conditions


@dataclass(frozen=True)
class Session:
    """One measurement campaign.

    Attributes:
        geometry: nominal model the calibration starts from.
        noise: 1-sigma measurement noise.
        leg_lengths: (N, 6) commanded leg lengths, mm.
        poses: (N, 6) measured poses (mm, rad): the platform in the base frame, or with
            ``frame == "tracker"`` the target in the tracker's frame.
        metadata: free-form JSON object.
        frame: ``"base"`` or ``"tracker"``.
        conditions: (N, 2) ``[elevation_deg, temperature_c]`` per sample, or None (no conditions given).
        session_index: (N,) which of several combined sessions each sample came from, or None (one session;
            see :func:`kinematics.campaign.combine_sessions`).
        tracker_scale_ppm: the instrument's scale uncertainty (1 sigma, parts per million of the distance), which
            self-calibration cannot see: it widens the predicted accuracy (docs/estimator.md).
        tracker_drift_mm: a constant drift of the instrument (1 sigma, mm), likewise.
    """

    geometry: Geometry
    noise: Noise
    leg_lengths: np.ndarray
    poses: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    frame: str = "base"
    conditions: np.ndarray | None = None
    session_index: np.ndarray | None = None
    tracker_scale_ppm: float = 0.0
    tracker_drift_mm: float = 0.0

    @property
    def n_sessions(self) -> int:
        """Number of combined sessions (1 for an uploaded one)."""
        return 1 if self.session_index is None else int(self.session_index.max()) + 1

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.leg_lengths.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """The Session document (docs/formats.md) (mm, deg)."""
        poses_deg = poses_rad_to_deg(self.poses)
        doc = {
            "geometry": self.geometry.to_dict(),
            "noise": self.noise.to_dict(),
            "samples": [
                {"leg_lengths": l.tolist(), "pose": q.tolist()}
                for l, q in zip(self.leg_lengths, poses_deg, strict=True)
            ],
            "metadata": self.metadata,
        }
        if self.conditions is not None:
            if np.all(self.conditions == self.conditions[0]):
                doc["conditions"] = conditions_to_dict(self.conditions[0])
            else:
                for sample, c in zip(doc["samples"], self.conditions, strict=True):
                    sample["conditions"] = conditions_to_dict(c)
        if self.frame != "base":
            doc["frame"] = self.frame
        for key in UNSEEN_FIELDS:
            if getattr(self, key):
                doc[key] = getattr(self, key)
        return doc

    @classmethod
    def from_dict(cls, doc: Any, default_geometry: Geometry | None = None, max_samples: int | None = None) -> Session:
        """Parse and validate a Session document.

        Args:
            doc: the JSON object.
            default_geometry: used when ``geometry`` is absent (e.g. the actuator's).
            max_samples: reject sessions with more samples than this.

        Raises:
            InputError: naming field and sample index on any malformed value.
        """
        if not isinstance(doc, dict):
            raise InputError("", "expected a Session object {geometry, noise, samples, metadata}")
        allowed = {"geometry", "noise", "samples", "metadata", "legs", "frame", "conditions", *UNSEEN_FIELDS}
        extra = set(doc) - allowed
        if extra:
            raise InputError("", unknown_fields(extra, allowed))
        if "geometry" in doc:
            geometry = Geometry.from_dict(doc["geometry"])
        elif default_geometry is not None:
            geometry = default_geometry
        else:
            raise InputError("geometry", "required: a Geometry object or a preset name such as 'paper'")
        if "noise" not in doc:
            raise InputError("noise", "required: {position_mm, orientation_deg} 1-sigma values")
        noise = Noise.from_dict(doc["noise"])
        frame = doc.get("frame", "base")
        if frame not in FRAMES:
            raise InputError(
                "frame",
                f"unknown frame {frame!r}: 'base' (platform poses in the base frame) or 'tracker' "
                "(target poses in the tracker's frame, registered during the calibration)",
            )
        scale, zero = parse_leg_units(doc.get("legs"))
        samples = doc.get("samples")
        if not isinstance(samples, list) or not samples:
            raise InputError("samples", "expected a non-empty list of {leg_lengths, pose}")
        if max_samples is not None and len(samples) > max_samples:
            raise InputError("samples", f"{len(samples)} samples exceed the limit of {max_samples}")
        parsed = _fast_samples(samples, scale, zero)
        if parsed is not None:
            legs, poses = parsed
            conditions = np.full((len(samples), 2), np.nan)
        else:
            legs, poses, conditions = _checked_samples(samples, scale, zero)
        metadata = checked_metadata(doc.get("metadata", {}))
        check_physical(legs, poses)
        unseen = {key: _unseen(doc, key) for key in UNSEEN_FIELDS}
        return cls(geometry, noise, legs, poses, metadata, frame, _session_conditions(doc, conditions), **unseen)


def _unseen(doc: dict, key: str) -> float:
    """A declared source self-calibration cannot see (:data:`UNSEEN_FIELDS`), 0 when absent."""
    unit, high = UNSEEN_FIELDS[key]
    if doc.get(key) is None:
        return 0.0
    value = number(doc[key], key)
    if not np.isfinite(value) or not 0.0 <= value <= high:
        raise InputError(key, f"must be a 1-sigma value in [0, {high:g}] {unit}, got {doc[key]!r}")
    return value


def _session_conditions(doc: dict, per_sample: np.ndarray) -> np.ndarray | None:
    """(N, 2) conditions: per sample where given, else the session's; None when none are given."""
    given = ~np.isnan(per_sample[:, 0])
    if "conditions" in doc:
        per_sample[~given] = parse_conditions(doc["conditions"], "conditions")
    elif given.any() and not given.all():
        k = int(np.flatnonzero(~given)[0])
        raise InputError(
            f"samples[{k}].conditions",
            "missing: give conditions for every sample, or once for the session ({elevation_deg, temperature_c})",
        )
    elif not given.any():
        return None
    return per_sample
