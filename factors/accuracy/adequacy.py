"""The accuracy claim of a calibration and the checks behind it (docs/estimator.md, "Accuracy and adequacy").

Three figures, each in mm (position) and deg (orientation), mean command error:

* the covariance's prediction over the declared workspace (seeded Latin-hypercube
  poses, conditions drawn over the calibrated range for a model with terms,
  modulo a rigid re-framing for tracker-frame data: :mod:`factors.drift.commands`);
* the cross-validated prediction error (:mod:`factors.accuracy.cross_validation`);
* the prediction, ``predicted = kappa sqrt(rms_cov^2 + m^2 + u^2)``: ``rms_cov`` the
  covariance's RMS error, ``m^2`` the model error the checks reveal (the
  cross-validated excess beyond :data:`~factors.thresholds.WIDEN_SE` standard
  errors, or what a significant structure test's effect leaves unabsorbed,
  whichever is larger; a test not told apart from another, ``alike``, counts the
  larger of the two readings), ``u^2`` the declared sources the data cannot reveal
  (tracker scale times the mean distance of the workspace from the tracker, a
  constant tracker drift), and ``kappa`` the covariance's mean / RMS ratio (so
  that ``predicted`` is a mean error like the others and never smaller than the
  covariance's).

``model_adequate`` is False when any structure test (:mod:`factors.accuracy.structure_tests`,
:mod:`factors.accuracy.leg_space_tests`) or the cross-validation is significant in their
Bonferroni family (a test another one explains, ``explained_by``, is not), None when no
check could run or the robust stage kept less than
:data:`~factors.thresholds.MIN_CHECKED_SHARE` of the data.
"""

from __future__ import annotations

import numpy as np

from factors.accuracy.block import Accuracy
from factors.accuracy.cross_validation import CrossValidation, cross_validate
from factors.accuracy.leg_space_tests import leg_space_tests
from factors.accuracy.repeatability import repeatability
from factors.accuracy.structure_tests import StructureTest, structure_tests
from factors.drift.commands import CommandSpace
from factors.problem.core import CalibrationProblem
from factors.problem.linearized import CalibrationFit
from factors.result.document import CalibrationResult
from factors.thresholds import ACCURACY_DRAWS, ACCURACY_POSES, ADEQUACY_LEVEL, MIN_CHECKED_SHARE, WIDEN_SE
from kinematics.simulate import workspace_poses
from kinematics.transforms import invert

# effects of the instrument, not of the machine: what the estimate absorbed of them is the command error
MEASUREMENT_EFFECTS = ("sample_order_trend",)
# effects drawn afresh in every session
SESSION_EFFECTS = ("session_offsets",)
CV_EFFECT = (
    "held-out data predicted worse than the covariance allows (cross-validation): the model misses an effect that "
    "changes between sessions or along a session"
)

PPM = 1e-6  # parts per million: the tracker's declared scale error is in ppm of the distance


def workspace_commands(result: CalibrationResult) -> CommandSpace:
    """The command space of ``result`` over its declared workspace (and calibrated conditions), with the
    re-framing removed for tracker-frame data."""
    return CommandSpace.of(result, result, ACCURACY_POSES, gauge=result.registration is not None)


def covariance_prediction(result: CalibrationResult, space: CommandSpace) -> tuple[np.ndarray, np.ndarray] | None:
    """(position mm, angle deg), each (draws, poses): command errors of covariance draws over the workspace, or
    None when the covariance is not finite."""
    if not np.all(np.isfinite(result.covariance)):
        return None
    return space.predicted_errors(result.covariance, ACCURACY_DRAWS)


def unseen_sources(result: CalibrationResult, problem: CalibrationProblem) -> dict[str, float]:
    """The declared sources self-calibration cannot see and their RMS share (mm) of the command error."""
    session = problem.session
    scale_ppm, drift_mm = session.tracker_scale_ppm, session.tracker_drift_mm
    if not scale_ppm and not drift_mm:
        return {}
    points = workspace_poses(result.nominal, ACCURACY_POSES)[:, :3]
    if result.registration is not None:
        tracker_T_base = invert(result.registration.base_T_tracker)
        points = points @ tracker_T_base[:3, :3].T + tracker_T_base[:3, 3]
    distance = float(np.mean(np.linalg.norm(points, axis=1)))
    share = float(np.hypot(scale_ppm * PPM * distance, drift_mm))
    return {
        "tracker_scale_ppm": float(scale_ppm),
        "tracker_drift_mm": float(drift_mm),
        "mean_distance_from_tracker_mm": distance,
        "position_mm": share,
    }


def flag(tests: list[StructureTest]) -> list[StructureTest]:
    """The tests with ``significant`` and ``level`` set for their Bonferroni family (a test another one explains,
    ``explained_by``, is not significant)."""
    from dataclasses import replace

    level = ADEQUACY_LEVEL / max(len(tests), 1)
    return [replace(t, significant=t.p_value < level and t.explained_by is None, level=level) for t in tests]


def _cv_test(cv: CrossValidation) -> StructureTest:
    return StructureTest(name="cross_validation", effect=CV_EFFECT, statistic=cv.chi2, dof=cv.dof, p_value=cv.p_value)


def model_error(
    cv: CrossValidation | None, tests: list[StructureTest], space: CommandSpace | None, n_params: int
) -> tuple[float, float]:
    """(position mm^2, orientation rad^2) model error the checks reveal (module docstring): the largest of the
    significant tests' (:func:`_revealed`); a test not told apart from another (``alike``) counts as the larger
    of the two readings."""
    by_name = {t.name: t for t in tests}
    pos = ori = 0.0
    for t in tests:
        if not t.significant:
            continue
        readings = [t] + ([by_name[t.alike]] if t.alike in by_name else [])
        for reading in readings:
            p, o = _revealed(reading, cv, space, n_params)
            pos, ori = max(pos, p), max(ori, o)
    return pos, ori


def _revealed(
    t: StructureTest, cv: CrossValidation | None, space: CommandSpace | None, n_params: int
) -> tuple[float, float]:
    """(position mm^2, orientation rad^2) model error of one test's effect.

    For an effect of the instrument (:data:`MEASUREMENT_EFFECTS`) the machine is what the estimate absorbed of
    it: the parameters' bias, mapped to commands over the workspace (``space``); for an effect of the machine, what
    the model could not absorb.
    """
    if t.name in MEASUREMENT_EFFECTS and t.parameter_bias is not None and space is not None:
        p, o = space.pose_changes(t.parameter_bias[:n_params])
        # the frame the instrument set up at a session's start is off by half the drift at its middle
        drift = t.coefficients.reshape(-1, 6)
        offset_pos = 0.25 * float(np.mean(np.sum(drift[:, :3] ** 2, axis=1)))
        offset_ori = 0.25 * float(np.mean(np.sum(drift[:, 3:] ** 2, axis=1)))
        return float(np.mean(p**2)) + offset_pos, float(np.mean(np.deg2rad(o) ** 2)) + offset_ori
    pos = ori = 0.0
    if t.name == "cross_validation" and cv is not None:
        pos = cv.model_position_ms - WIDEN_SE * cv.model_position_se
        ori = cv.model_orientation_ms - WIDEN_SE * cv.model_orientation_se
    # per-session constants: what the model left unabsorbed is (S - F) of the S sessions' variation; a new
    # session draws the whole of it
    fresh = t.columns / t.dof if t.name in SESSION_EFFECTS else 1.0
    return max(pos, fresh * t.explained_position_ms), max(ori, fresh * t.explained_orientation_ms)


def _basis(model_error: bool, unseen: bool, machine: dict | None) -> str:
    """What the prediction is made of, in words."""
    trusted = machine is not None and machine["trusted"]
    return (
        "the covariance"
        + (" widened by the model error the checks reveal" if model_error else "")
        + (" and the declared sources the data cannot reveal" if unseen else "")
        + (" and the machine's repeatability (repeatability_mm)" if trusted else "")
        + ("" if machine is None or trusted else "; the learned noise's excess was taken as the instrument's")
    )


def assess_accuracy(result: CalibrationResult, fit: CalibrationFit) -> Accuracy:
    """The accuracy block of a solved calibration (module docstring); the estimate is not changed."""
    problem, lin = fit.problem, fit.linearize(result.variance_factor)
    cv, cv_reason = cross_validate(lin)
    leg_tests = leg_space_tests(lin, result.options.pitch_lead_mm)
    tests = flag(structure_tests(lin) + leg_tests + ([_cv_test(cv)] if cv is not None else []))
    reasons = [
        f"{t.effect} ({t.name}: p = {t.p_value:.2g} against a family level of {t.level:.2g})"
        for t in tests
        if t.significant
    ]
    if cv_reason is not None:
        reasons.append(f"not cross-validated: {cv_reason}")
    adequate = None if not tests else not any(t.significant for t in tests)
    kept = float(lin.kept.mean())
    if kept < MIN_CHECKED_SHARE:
        adequate = None  # what is left of the data cannot speak for the model
        reasons.append(f"not checked: only {100 * kept:.0f} % of the pose components were kept")
    space = workspace_commands(result)
    predicted = covariance_prediction(result, space)
    unseen = unseen_sources(result, problem)
    m_pos, m_ori = model_error(cv, tests, space, result.n_params)
    machine = repeatability(result)
    added = machine if machine is not None and machine["trusted"] else None
    figures = [None, None, None, None]
    if predicted is not None:
        for k, (values, extra) in enumerate(
            ((predicted[0], m_pos + unseen.get("position_mm", 0.0) ** 2), (predicted[1], np.rad2deg(1) ** 2 * m_ori))
        ):
            mean, rms = float(values.mean()), float(np.sqrt(np.mean(values**2)))
            figures[k] = mean
            figures[2 + k] = mean * float(np.sqrt(1.0 + extra / rms**2)) if rms > 0 else mean
            if added:  # independent of the calibration's error at every pose: the mean figures add in quadrature
                figures[2 + k] = float(np.hypot(figures[2 + k], added[("position_mm", "orientation_deg")[k]]))
    basis = _basis(m_pos > 0 or m_ori > 0, bool(unseen), machine)
    frame = "; modulo a rigid re-framing (tracker-frame data)" if result.registration is not None else ""
    conditions = ", conditions over the calibrated range" if result.conditions is not None else ""
    return Accuracy(
        covariance_position_mm=figures[0],
        covariance_orientation_deg=figures[1],
        covariance_basis=f"mean over {ACCURACY_POSES} seeded workspace poses{conditions}{frame}",
        cross_validated_position_mm=None if cv is None else cv.position_mm,
        cross_validated_orientation_deg=None if cv is None else cv.orientation_deg,
        cross_validation=None if cv is None else cv.to_dict(),
        predicted_position_mm=figures[2],
        predicted_orientation_deg=figures[3],
        predicted_basis=basis,
        model_adequate=adequate,
        reasons=tuple(reasons),
        tests=tuple(t.to_dict() for t in tests),
        unseen=unseen,
        repeatability_mm=None if added is None else added["position_mm"],
        repeatability=machine,
    )
