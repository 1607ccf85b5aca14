"""Plausibility bounds of measurement documents: what no measurement of a hexapod can be (a unit mistake or a typo).

Checked where a Session document is parsed, for every front end; the messages name the sample and quote the value.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from kinematics.errors import InputError

# A measured pose farther than this from the base frame's origin (mm), or an Euler angle beyond a full turn
# (deg), is a unit mistake or a typo: refused where the session is parsed, quoting the value.
PHYSICAL_POSE_MM = 1e5
PHYSICAL_ANGLE_DEG = 360.0

METADATA_MAX_DEPTH = 8
METADATA_MAX_BYTES = 65_536


def checked_metadata(metadata: Any) -> dict:
    """The free-form metadata object, at most ``METADATA_MAX_DEPTH`` levels deep and ``METADATA_MAX_BYTES`` as JSON."""
    import json

    if not isinstance(metadata, dict):
        raise InputError("metadata", "expected a JSON object")

    def too_deep(value: Any) -> bool:  # iterative: a document nested thousands deep must not recurse
        stack = [(value, 0)]
        while stack:
            v, level = stack.pop()
            if isinstance(v, dict | list):
                if level >= METADATA_MAX_DEPTH:
                    return True
                stack.extend((child, level + 1) for child in (v.values() if isinstance(v, dict) else v))
        return False

    if too_deep(metadata):
        raise InputError("metadata", f"nested deeper than {METADATA_MAX_DEPTH} levels")
    if len(json.dumps(metadata, default=str)) > METADATA_MAX_BYTES:
        raise InputError("metadata", f"larger than {METADATA_MAX_BYTES} bytes as JSON")
    return metadata


def check_physical(legs: np.ndarray, poses: np.ndarray) -> None:
    """Refuse legs beyond 100 m and poses beyond ``PHYSICAL_POSE_MM`` / ``PHYSICAL_ANGLE_DEG``, naming the sample."""
    bad_legs = legs > PHYSICAL_POSE_MM
    if bad_legs.any():
        k, i = (int(v) for v in np.argwhere(bad_legs)[0])
        raise InputError(f"samples[{k}].leg_lengths[{i}]", f"{legs[k, i]:.6g} mm is no leg length (mm expected)")
    limit = np.r_[[PHYSICAL_POSE_MM] * 3, np.deg2rad([PHYSICAL_ANGLE_DEG] * 3)]
    bad = np.abs(poses) > limit
    if bad.any():
        k, a = (int(v) for v in np.argwhere(bad)[0])
        value, unit = (poses[k, a], "mm") if a < 3 else (np.rad2deg(poses[k, a]), "deg")
        axis = ("x", "y", "z", "roll", "pitch", "yaw")[a]
        raise InputError(
            f"samples[{k}].pose",
            f"{axis} is {value:.6g} {unit}: beyond {limit[a] if a < 3 else PHYSICAL_ANGLE_DEG:g} {unit} no measured "
            "pose lies (mm and deg expected)",
        )
