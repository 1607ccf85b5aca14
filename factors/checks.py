"""Stage 1 of the pipeline: input checks before anything is solved.

Impossible input raises :class:`kinematics.errors.InputError` naming the field
and the sample; doubtful input gives warnings. Tracker-frame poses are checked
after mapping them into the base frame with the hand-eye start.
"""

from __future__ import annotations

import numpy as np

from factors.identifiability import problem_identifiability
from factors.problem import CalibrationProblem
from kinematics.errors import InputError
from kinematics.geometry import Geometry
from kinematics.inverse import leg_lengths

# Leg residuals at the nominal this large cannot come from parameter errors of a
# few mm: the poses or legs are in the wrong unit or frame.
IMPLAUSIBLE_RESIDUAL_MM = 20.0
# Plausible ranges, relative to the nominal at home: a leg changes by far less
# than half its length over any real stroke, and the platform stays within
# half a leg length and 45 deg of home.
LEG_RANGE = (0.5, 1.5)
MAX_ANGLE_DEG = 45.0


def median_nominal_residual(geometry: Geometry, lengths: np.ndarray, poses: np.ndarray) -> float:
    """Median |leg residual| (mm) of the model ``geometry`` at measured poses (N, 6; mm, rad)."""
    return float(np.median(np.abs(lengths - leg_lengths(geometry, poses))))


def _check_leg_range(geometry: Geometry, lengths: np.ndarray) -> None:
    home = leg_lengths(geometry, geometry.home_pose)
    low, high = LEG_RANGE[0] * home.min(), LEG_RANGE[1] * home.max()
    bad = np.flatnonzero(np.any((lengths < low) | (lengths > high), axis=1))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"samples[{k}].leg_lengths",
            f"{lengths[k].round(3).tolist()} mm is outside the plausible range "
            f"[{low:.1f}, {high:.1f}] mm of this actuator ({bad.size} samples)",
        )


def _check_pose_range(geometry: Geometry, poses: np.ndarray) -> None:
    home = leg_lengths(geometry, geometry.home_pose)
    offset = np.linalg.norm(poses[:, :3] - geometry.home_pose[:3], axis=1)
    angles = np.rad2deg(np.abs(poses[:, 3:])).max(axis=1)
    bad = np.flatnonzero((offset > 0.5 * home.mean()) | (angles > MAX_ANGLE_DEG))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"samples[{k}].pose",
            f"is {offset[k]:.1f} mm and {angles[k]:.1f} deg from home, far outside any workspace of this "
            f"actuator ({bad.size} samples); poses are [x, y, z] in mm (absolute, z near the home height "
            f"{geometry.home_height:g} mm) and angles in deg",
        )


def check_input(problem: CalibrationProblem) -> list[str]:
    """Check a problem's samples; returns warnings.

    Raises:
        InputError: too few samples for the unknowns, legs or poses outside any
            plausible range, unit mistakes (metres, radians), or legs and poses that
            disagree with the nominal far beyond parameter errors.
    """
    session, geometry = problem.session, problem.nominal
    warnings: list[str] = []
    n, n_min = session.n_samples, problem.min_samples
    if n < n_min:
        raise InputError(
            "samples",
            f"{n} samples cannot determine {problem.n_params} parameters: at least {n_min} are needed "
            "(6 leg equations each); 50 well-spread poses are recommended",
        )
    _check_leg_range(geometry, session.leg_lengths)
    poses = problem.base_frame_poses(problem.initial_state())
    median = median_nominal_residual(geometry, session.leg_lengths, poses)
    # A unit mistake fits the nominal far worse than the same data read in the
    # likely intended unit: test the two common ones explicitly.
    for label, scale in (
        ("angles look like radians where degrees are expected", np.r_[1, 1, 1, 180 / np.pi * np.ones(3)]),
        ("positions look like metres where millimetres are expected", np.r_[1e3, 1e3, 1e3, 1, 1, 1]),
    ):
        alternative = median_nominal_residual(geometry, session.leg_lengths, poses * scale)
        if median > 1.0 and alternative < 0.2 * median:
            raise InputError(
                "samples",
                f"{label}: read as given, legs and poses disagree with the nominal model by a median of "
                f"{median:.2f} mm, but by {alternative:.2f} mm after conversion. Send mm and deg.",
            )
    _check_pose_range(geometry, poses)
    if median > IMPLAUSIBLE_RESIDUAL_MM:
        raise InputError(
            "samples",
            f"leg lengths and poses disagree with the nominal model by a median of {median:.1f} mm, far beyond "
            "parameter errors of a few mm and the declared noise: check units (mm, deg), the leg-length zero "
            "and the frame of the poses.",
        )
    angle_span_deg = float(np.rad2deg(np.ptp(poses[:, 3:], axis=0)).max())
    position_span_mm = float(np.ptp(poses[:, :3], axis=0).max())
    if angle_span_deg < 0.1 and position_span_mm > 1.0:
        warnings.append(
            f"the angles span only {angle_span_deg:.3g} deg while the positions span {position_span_mm:.3g} mm: "
            "if the angles were given in radians, convert them to degrees"
        )
    _, unique_counts = np.unique(np.round(session.poses, 9), axis=0, return_counts=True)
    if unique_counts.size == 1:
        warnings.append("all samples are at one pose: most parameter combinations are unidentifiable")
    elif np.any(unique_counts > 1):
        warnings.append(f"{int(np.sum(unique_counts[unique_counts > 1] - 1))} duplicate poses in the session")
    return warnings


def check_identifiable_without_priors(problem: CalibrationProblem) -> None:
    """With the priors off the data alone must identify every parameter: check before solving.

    Raises:
        InputError: naming how many combinations the pose set identifies.
    """
    if problem.prior_sigmas is not None:
        return
    ident = problem_identifiability(problem, problem.initial_state(), np.ones((problem.n_samples, 6)))
    if ident["rank"] < problem.n_params:
        raise InputError(
            "samples",
            f"the pose set identifies only {ident['rank']} of {problem.n_params} parameter combinations and "
            "priors are off (prior_sigma_mm = null): add well-spread poses or enable the priors",
        )
