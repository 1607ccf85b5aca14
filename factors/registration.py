"""Where a tracker stood: the registration of tracker-frame data (typed, with its document form).

``base_T_tracker`` maps tracker-frame coordinates into the base frame and
``platform_T_target`` target-frame coordinates into the platform frame (4x4,
mm); their covariances are 6x6 in GTSAM's tangent order [rotation (rad),
translation (mm)]. In documents the poses are [x, y, z, roll, pitch, yaw] in mm
and deg (docs/formats.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinematics.errors import InputError
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg
from kinematics.transforms import invert, matrix_pose, pose_matrix


def read_matrix(doc: Any, key: str, where: str, n: int) -> np.ndarray:
    """An n x n matrix at ``doc[key]`` (JSON nulls read as NaN); InputError naming ``where.key``."""
    try:
        rows = doc[key]
        value = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}.{key}", f"expected a {n} x {n} matrix") from None
    if value.shape != (n, n):
        raise InputError(f"{where}.{key}", f"expected a {n} x {n} matrix, got {list(value.shape)}")
    return value


def _pose_doc(T: np.ndarray) -> list[float]:
    return poses_rad_to_deg(matrix_pose(T)).tolist()


def _pose_from_doc(value: Any, where: str) -> np.ndarray:
    try:
        q = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(where, "expected [x, y, z, roll, pitch, yaw] in mm and deg") from None
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise InputError(where, "expected 6 finite numbers [x, y, z, roll, pitch, yaw] in mm and deg")
    return pose_matrix(poses_deg_to_rad(q))


@dataclass(frozen=True)
class Registration:
    """Where a tracker stood: the registration of a tracker-frame calibration (or re-registration).

    Attributes:
        base_T_tracker: (4, 4) the tracker frame in the base frame (mm).
        platform_T_target: (4, 4) the target frame in the platform frame (mm).
        base_T_tracker_covariance, platform_T_target_covariance: (6, 6) in GTSAM's tangent
            order [rotation (rad), translation (mm)].
        gauge: how the base and platform frames are defined.
        initial_base_T_tracker: (4, 4) the hand-eye start, or None.
    """

    base_T_tracker: np.ndarray
    platform_T_target: np.ndarray
    base_T_tracker_covariance: np.ndarray
    platform_T_target_covariance: np.ndarray
    gauge: str
    initial_base_T_tracker: np.ndarray | None = None

    def base_T_platform(self, tracker_T_target: np.ndarray) -> np.ndarray:
        """(N, 4, 4) platform poses in the base frame of (N, 4, 4) tracker measurements: ``X M Y^-1``."""
        return self.base_T_tracker @ tracker_T_target @ invert(self.platform_T_target)

    def to_dict(self) -> dict[str, Any]:
        """The ``registration`` block (poses as [x, y, z, roll, pitch, yaw] in mm and deg)."""
        doc: dict[str, Any] = {
            "frame": "tracker",
            "gauge": self.gauge,
            "base_T_tracker": _pose_doc(self.base_T_tracker),
            "platform_T_target": _pose_doc(self.platform_T_target),
            "base_T_tracker_covariance": self.base_T_tracker_covariance.tolist(),
            "platform_T_target_covariance": self.platform_T_target_covariance.tolist(),
        }
        if self.initial_base_T_tracker is not None:
            doc["initial_base_T_tracker"] = _pose_doc(self.initial_base_T_tracker)
        return doc

    @classmethod
    def from_dict(cls, doc: Any, where: str = "registration") -> Registration:
        """Read a ``registration`` block.

        Raises:
            InputError: naming the field on a missing or malformed value.
        """
        if not isinstance(doc, dict):
            raise InputError(where, "expected a registration object")
        initial = doc.get("initial_base_T_tracker")
        return cls(
            base_T_tracker=_pose_from_doc(doc.get("base_T_tracker"), f"{where}.base_T_tracker"),
            platform_T_target=_pose_from_doc(doc.get("platform_T_target"), f"{where}.platform_T_target"),
            base_T_tracker_covariance=read_matrix(doc, "base_T_tracker_covariance", where, 6),
            platform_T_target_covariance=read_matrix(doc, "platform_T_target_covariance", where, 6),
            gauge=str(doc.get("gauge", "")),
            initial_base_T_tracker=None
            if initial is None
            else _pose_from_doc(initial, f"{where}.initial_base_T_tracker"),
        )
