"""What may be commanded: the declared stroke and workspace of an actuator, and what is never possible.

Anything that produces leg lengths for hardware checks them here. With limits
declared on the geometry (``stroke_mm``, ``workspace``), a pose outside the
workspace or a leg outside its stroke is refused; with none declared only the
clearly impossible is (legs <= 0 or not finite, a pose more than ``MAX_OFFSET_MM``
from home). Errors name the row (``poses[k]``), the axis or leg and the limit.
"""

from __future__ import annotations

import logging

import numpy as np

from kinematics.errors import InputError
from kinematics.geometry import Geometry

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
MAX_OFFSET_MM = 1000.0
# Never computed, whatever the override: no hexapod pose is 100 m from home or turned by more than a
# half turn, and no leg is 100 m long.
PHYSICAL_OFFSET_MM = 1e5
PHYSICAL_ANGLE_RAD = np.pi
PHYSICAL_LEG_MM = 1e5
log = logging.getLogger("subcal.limits")


def check_physical_poses(model: Geometry, poses: np.ndarray, field: str) -> None:
    """Refuse poses (N, 6; mm, rad) no actuator takes, whatever ``allow_outside_limits`` says.

    Raises:
        InputError: naming the row and axis, and quoting the value (mm, deg).
    """
    offset = np.abs(poses - model.home_pose)
    bad = ~np.isfinite(poses) | (offset > np.r_[[PHYSICAL_OFFSET_MM] * 3, [PHYSICAL_ANGLE_RAD] * 3])
    if bad.any():
        k, a = (int(v) for v in np.argwhere(bad)[0])
        value = poses[k, a] if a < 3 else np.rad2deg(poses[k, a])
        unit, limit = ("mm from home", f"{PHYSICAL_OFFSET_MM:g} mm") if a < 3 else ("deg", "180 deg")
        raise InputError(
            f"{field}[{k}]",
            f"{AXES[a]} is {value:.6g} {unit}: beyond {limit} no actuator goes (mm and deg expected; "
            "allow_outside_limits does not apply)",
        )


def check_leg_values(lengths: np.ndarray, field: str) -> None:
    """Refuse leg lengths (N, 6; mm) that are not positive, not finite, or beyond 100 m, whatever the override."""
    bad = ~np.isfinite(lengths) | (lengths <= 0) | (lengths > PHYSICAL_LEG_MM)
    if bad.any():
        k, i = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(
            f"{field}[{k}][{i}]",
            f"leg {i + 1} is {lengths[k, i]:.6g} mm: leg lengths must be positive mm below {PHYSICAL_LEG_MM:g}",
        )


def _unit_hint(model: Geometry, pose: np.ndarray) -> str:
    """A sentence when a pose (6,; mm, rad) read as metres would sit near home: the usual mistake."""
    scaled = pose[:3] * 1e3 - model.home_pose[:3]
    reach = model.workspace.half_range[:3] if model.workspace is not None else np.full(3, MAX_OFFSET_MM)
    if np.all(np.abs(scaled) <= reach * (1 + 1e-9)) and np.any(np.abs(pose[:3]) > 0):
        return "; the position looks like metres: send mm"
    return ""


def _override(overridable: bool) -> str:
    return " (allow_outside_limits overrides)" if overridable else ""


def check_stroke(
    model: Geometry, lengths: np.ndarray, field: str, overridable: bool = True, measured: bool = False
) -> None:
    """Refuse leg lengths (N, 6; mm) outside the declared stroke, naming the row and the leg.

    ``measured``: legs a session recorded (``field[k].leg_lengths[i]``, 1e-9 mm of rounding allowed, the count
    of samples outside); else commands (``field[k]``, and the override when the caller offers one).
    """
    if model.stroke_mm is None:
        return
    low, high = model.stroke_mm[:, 0], model.stroke_mm[:, 1]
    rounding = 1e-9 if measured else 0.0
    outside = (lengths < low - rounding) | (lengths > high + rounding)
    if not outside.any():
        return
    k, i = (int(v) for v in np.argwhere(outside)[0])
    limit = f"outside its declared stroke [{low[i]:g}, {high[i]:g}] mm"
    if measured:
        n = int(outside.any(axis=1).sum())
        raise InputError(
            f"{field}[{k}].leg_lengths[{i}]", f"leg {i + 1} is {lengths[k, i]:.3f} mm, {limit} ({n} samples outside)"
        )
    raise InputError(f"{field}[{k}]", f"leg {i + 1} would be {lengths[k, i]:.3f} mm, {limit}{_override(overridable)}")


def check_command(
    model: Geometry,
    poses: np.ndarray,
    lengths: np.ndarray,
    field: str,
    allow_outside_limits: bool = False,
    overridable: bool = True,
) -> None:
    """Refuse commands outside the declared limits (poses (N, 6) mm, rad; lengths (N, 6) mm).

    ``overridable``: the caller offers ``allow_outside_limits`` (the message says so only then).

    Raises:
        InputError: for the first offending row.
    """
    bad = np.flatnonzero(~np.all(np.isfinite(lengths), axis=1) | np.any(lengths <= 0, axis=1))
    if bad.size:
        raise InputError(f"{field}[{bad[0]}]", "no leg lengths command this: they overflow or are not positive (mm)")
    if allow_outside_limits:
        if model.stroke_mm is not None or model.workspace is not None:
            log.warning("commands computed outside the declared limits (allow_outside_limits) for %d rows", len(poses))
        return
    offset = poses - model.home_pose
    if model.workspace is not None:
        half = model.workspace.half_range
        outside = np.abs(offset) > half * (1 + 1e-9)
        if outside.any():
            k, a = (int(v) for v in np.argwhere(outside)[0])
            unit, scale = ("mm", 1.0) if a < 3 else ("deg", np.rad2deg(1.0))
            raise InputError(
                f"{field}[{k}]",
                f"{AXES[a]} is {offset[k, a] * scale:+.3f} {unit} from home, outside the declared workspace "
                f"+-{half[a] * scale:g} {unit}{_unit_hint(model, poses[k])}{_override(overridable)}",
            )
    check_stroke(model, lengths, field, overridable)
    if model.workspace is None and model.stroke_mm is None:
        far = np.flatnonzero(np.linalg.norm(offset[:, :3], axis=1) > MAX_OFFSET_MM)
        if far.size:
            k = int(far[0])
            raise InputError(
                f"{field}[{k}]",
                f"is {np.linalg.norm(offset[k, :3]):.0f} mm from home: no actuator of this kind goes there (mm "
                f"expected; no stroke or workspace is declared for this actuator){_unit_hint(model, poses[k])}",
            )


def commanded_leg_lengths(model: Geometry, poses: np.ndarray, allow_outside_limits: bool = False) -> np.ndarray:
    """(N, 6) leg commands (mm) for poses (N, 6; mm, rad), checked against the declared limits.

    The library's entry point for commands that go to hardware (``leg_lengths`` itself is the
    unchecked kinematics the estimator uses).

    Raises:
        InputError: naming the pose, the axis or leg, and the limit (see :func:`check_command`).
    """
    from kinematics.inverse import leg_lengths

    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    with np.errstate(all="ignore"):
        lengths = leg_lengths(model, poses)
    check_command(model, poses, lengths, "poses", allow_outside_limits)
    return lengths


def leg_limits(
    geometry: Geometry, stroke_mm: tuple[float, float] | None = None, field: str = "stroke_mm"
) -> tuple[np.ndarray, np.ndarray]:
    """(6,) lower and upper leg limits (mm): the declared stroke, narrowed by ``stroke_mm``; +-inf where none.

    Raises:
        InputError: naming ``field`` when the limits exclude the legs of the home pose (no stroke that
            excludes home is accepted: the actuator could not even be commanded home).
    """
    from kinematics.inverse import leg_lengths

    low, high = np.full(6, -np.inf), np.full(6, np.inf)
    if geometry.stroke_mm is not None:
        low, high = geometry.stroke_mm[:, 0].copy(), geometry.stroke_mm[:, 1].copy()
    if stroke_mm is not None:
        low, high = np.maximum(low, stroke_mm[0]), np.minimum(high, stroke_mm[1])
    with np.errstate(all="ignore"):
        home = leg_lengths(geometry, geometry.home_pose[None])[0]
    outside = ~((home >= low) & (home <= high))
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise InputError(
            field,
            f"leg {i + 1} is {home[i]:.3f} mm at home (home height {geometry.home_height:g} mm), outside the stroke "
            f"[{low[i]:g}, {high[i]:g}] mm: a stroke must include the home pose (mm)",
        )
    return low, high
