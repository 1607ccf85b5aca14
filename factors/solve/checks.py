"""Stage 1 of the pipeline: input checks before anything is solved, derived from the actuator.

Limits come from what the geometry declares (``stroke_mm``, ``workspace``);
without them only what is clearly impossible is refused (non-finite values and
non-positive legs are refused when the session is parsed; here: a platform
pushed through the base). Unit mistakes (metres, radians) are refused only when
the other unit fits the nominal clearly better. A nominal that fits poorly is a
warning with a hint (``"frame": "tracker"`` when a rigid transform explains
most of it), never a refusal. Tracker-frame poses are checked after mapping
them into the base frame with the hand-eye start. Impossible input raises
:class:`kinematics.errors.InputError` naming the field and the sample.
"""

from __future__ import annotations

import numpy as np

from factors.problem.core import CalibrationProblem
from factors.solve.identifiability import problem_identifiability
from factors.thresholds import (
    COMPUTED_POSE_MM,
    COMPUTED_SHARE,
    MIN_REDUNDANCY,
    UNIT_CHECK_SIGMA,
    UNIT_RATIO,
    WORKSPACE_MARGIN,
)
from kinematics.errors import InputError
from kinematics.geometry import Geometry
from kinematics.inverse import leg_lengths, leg_vectors
from kinematics.limits import check_stroke
from kinematics.session import Session

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def median_nominal_residual(geometry: Geometry, lengths: np.ndarray, poses: np.ndarray) -> float:
    """Median |leg residual| (mm) of the model ``geometry`` at measured poses (N, 6; mm, rad)."""
    with np.errstate(all="ignore"):
        return float(np.median(np.abs(lengths - leg_lengths(geometry, poses))))


def centred_nominal_misfit(geometry: Geometry, lengths: np.ndarray, poses: np.ndarray) -> float:
    """Median |leg residual| (mm) of the nominal at poses (N, 6; mm, rad) after removing each leg's median.

    Parameter errors of the size of the tolerances shift each leg by a nearly constant amount over a
    workspace; a unit mistake does not. Centred, the two differ by orders of magnitude (measured over
    both presets and workspace scales 0.1-1: conversions that undo a mistake fit 40x better or more,
    wrong conversions of good data 400x worse or more).
    """
    with np.errstate(all="ignore"):
        r = lengths - leg_lengths(geometry, poses)
        return float(np.median(np.abs(r - np.median(r, axis=0))))


def leg_noise_mm(problem: CalibrationProblem) -> float:
    """Typical 1-sigma leg misfit (mm) the declared noise causes (angles acting at half a leg length)."""
    geometry, noise = problem.nominal, problem.noise
    home = float(np.mean(leg_lengths(geometry, geometry.home_pose)))
    return float(np.hypot(noise.position_mm, np.deg2rad(noise.orientation_deg) * 0.5 * home) + noise.leg_length_mm)


def plausible_misfit_mm(problem: CalibrationProblem) -> float:
    """Leg misfit of the nominal (mm) that parameter errors and noise explain: above it, look for a mistake.

    Three prior sigmas of the joints and offsets (10 mm by default; with the priors off a
    hundredth of the mean home leg length), at most 5 % of a leg, plus ten noise sigmas.
    """
    geometry = problem.nominal
    home = float(np.mean(leg_lengths(geometry, geometry.home_pose)))
    sigmas = problem.prior_sigmas
    mm = [] if sigmas is None else [s for s, u in zip(sigmas, problem.layout.units, strict=True) if u == "mm"]
    tolerance = 3.0 * float(np.median(mm)) if mm and np.all(np.isfinite(mm)) else 0.01 * home
    return min(tolerance, 0.05 * home) + 10.0 * leg_noise_mm(problem)


def check_workspace(geometry: Geometry, poses: np.ndarray, field: str = "samples") -> None:
    """Refuse poses (N, 6; mm, rad) clearly outside the declared workspace, naming sample, axis and limit."""
    if geometry.workspace is None:
        return
    half = geometry.workspace.half_range
    floor = np.r_[1.0, 1.0, 1.0, np.deg2rad([0.1, 0.1, 0.1])]
    excess = np.abs(poses - geometry.home_pose) - (half * (1 + WORKSPACE_MARGIN) + floor)
    bad = excess > 0
    if bad.any():
        k, a = (int(v) for v in np.argwhere(bad)[0])
        offset = poses[k, a] - geometry.home_pose[a]
        unit, scale = ("mm", 1.0) if a < 3 else ("deg", np.rad2deg(1.0))
        raise InputError(
            f"{field}[{k}].pose",
            f"{AXES[a]} is {offset * scale:+.3f} {unit} from home, outside the declared workspace "
            f"+-{half[a] * scale:g} {unit} ({int(bad.any(axis=1).sum())} samples outside); poses are absolute "
            f"(z near the home height {geometry.home_height:g} mm), angles in deg",
        )


def check_through_base(geometry: Geometry, poses: np.ndarray, field: str = "samples") -> None:
    """Refuse poses that put a platform joint on the other side of its base joint than at home."""
    side = np.sign(leg_vectors(geometry, geometry.home_pose)[:, 2])
    with np.errstate(all="ignore"):
        flipped = np.sign(leg_vectors(geometry, poses)[..., 2]) * side <= 0
    if flipped.any():
        k = int(np.flatnonzero(flipped.any(axis=1))[0])
        raise InputError(
            f"{field}[{k}].pose",
            f"puts the platform through the base (z = {poses[k, 2]:.1f} mm; home height "
            f"{geometry.home_height:g} mm): poses are absolute, in mm and deg",
        )


UNIT_MISTAKES = (
    ("the angles are in radians where degrees are expected", np.r_[1, 1, 1, 180 / np.pi * np.ones(3)]),
    ("the positions are in metres where millimetres are expected", np.r_[1e3, 1e3, 1e3, 1, 1, 1]),
)


def unit_mistake(problem: CalibrationProblem, poses: np.ndarray) -> tuple[str, float, float] | None:
    """The unit mistake that explains the nominal's misfit: (sentence, centred misfit as given and after
    conversion, mm), or None.

    The one test of radians-for-degrees and metres-for-millimetres (the input checks refuse with it,
    the quality gate names it as the likely cause): the poses (N, 6; mm, rad) read in the other unit
    must fit the nominal at least ``1 / UNIT_RATIO`` times better than as given, each leg's median
    removed (:func:`centred_nominal_misfit`).
    """
    session, geometry = problem.session, problem.nominal
    as_given = centred_nominal_misfit(geometry, session.leg_lengths, poses)
    best = None
    for label, scale in UNIT_MISTAKES:
        alternative = centred_nominal_misfit(geometry, session.leg_lengths, poses * scale)
        if alternative < UNIT_RATIO * as_given and (best is None or alternative < best[2]):
            best = (label, as_given, alternative)
    return best


def _refuse_unit_mistake(problem: CalibrationProblem, poses: np.ndarray) -> None:
    """Refuse when the poses read in another unit fit the nominal clearly better (:func:`unit_mistake`)."""
    found = unit_mistake(problem, poses)
    if found is not None:
        label, as_given, alternative = found
        raise InputError(
            "samples",
            f"{label}: read as given, the nominal model's leg misfit varies by a median of {as_given:.3g} mm from "
            f"pose to pose (each leg's constant part removed), but by {alternative:.3g} mm after conversion. "
            "Send mm and deg.",
        )


def _refuse_computed_poses(problem: CalibrationProblem, poses: np.ndarray) -> None:
    """Refuse poses that the nominal model fits to numerical precision: computed from the commands, not measured."""
    session = problem.session
    with np.errstate(all="ignore"):
        misfit = np.abs(session.leg_lengths - leg_lengths(problem.nominal, poses))
    exact = np.all(misfit < COMPUTED_POSE_MM, axis=1)
    if exact.mean() > COMPUTED_SHARE:
        raise InputError(
            "samples",
            f"{int(exact.sum())} of {session.n_samples} samples fit the nominal model to within "
            f"{COMPUTED_POSE_MM:g} mm on every leg: these poses were computed from the commands (or the legs "
            "from the poses), not measured. Send the poses the instrument measured (mm, deg)",
        )


def rigid_transform_explains(session: Session, median: float) -> float | None:
    """Median leg misfit (mm) after the best rigid re-framing of the poses, if it explains most of ``median``."""
    from kinematics.forward import forward_kinematics
    from kinematics.transforms import hand_eye, invert, matrix_pose, pose_matrix

    if session.n_samples < 3:
        return None
    fk = forward_kinematics(session.geometry, session.leg_lengths)
    if not fk.converged.all():
        return None
    M = pose_matrix(session.poses)
    X, Y = hand_eye(pose_matrix(fk.poses), M)
    mapped = matrix_pose(X @ M @ invert(Y))
    after = median_nominal_residual(session.geometry, session.leg_lengths, mapped)
    return after if after < UNIT_RATIO * median else None


def check_input(problem: CalibrationProblem) -> list[str]:
    """Check a problem's samples against the actuator's declared limits; returns warnings.

    Raises:
        InputError: too few samples for the unknowns, legs outside the declared stroke,
            poses outside the declared workspace or through the base, unit mistakes.
    """
    session, geometry = problem.session, problem.nominal
    warnings: list[str] = []
    n, n_min = session.n_samples, problem.required_samples
    if n < n_min:
        # refused at the door (upload, the CLI's start): without MIN_REDUNDANCY redundant components no outlier
        # can be found, the noise not learned and the residuals check nothing, so no verdict would mean anything
        raise InputError(
            "samples",
            f"{n} samples cannot calibrate {problem.n_params} parameters: at least {n_min} are needed (6 leg "
            f"equations each: the {problem.n_unknowns - problem.n_gauge} free unknowns and {MIN_REDUNDANCY:g} "
            "redundant ones to find outliers and learn the noise); 50 well-spread poses are recommended",
        )
    check_stroke(geometry, session.leg_lengths, "samples", measured=True)
    poses = problem.base_frame_poses(problem.initial_state())
    median = median_nominal_residual(geometry, session.leg_lengths, poses)
    plausible = plausible_misfit_mm(problem)
    _refuse_computed_poses(problem, poses)
    if median > UNIT_CHECK_SIGMA * leg_noise_mm(problem):
        _refuse_unit_mistake(problem, poses)
    check_through_base(geometry, poses)
    check_workspace(geometry, problem.commanded_poses(problem.initial_state()))
    if median > plausible:
        hint = "check units (mm, deg), the leg-length zero and the frame of the poses"
        if problem.frame == "base" and (after := rigid_transform_explains(session, median)) is not None:
            hint = (
                f"a rigid transform of the poses brings it to {after:.2f} mm: if they were measured in the "
                'tracker\'s own frame, send "frame": "tracker"'
            )
        warnings.append(
            f"legs and poses disagree with the nominal model by a median of {median:.2f} mm, more than parameter "
            f"errors and the noise explain ({plausible:.2f} mm): {hint}"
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
    if not problem.tolerance_priors_off:
        return
    ident = problem_identifiability(problem, problem.initial_state(), np.ones((problem.n_samples, 6)))
    if ident["rank"] < problem.n_params:
        raise InputError(
            "samples",
            f"the pose set identifies only {ident['rank']} of {problem.n_params} parameter combinations and "
            "priors are off (prior_sigma_mm = null): add well-spread poses or enable the priors",
        )
