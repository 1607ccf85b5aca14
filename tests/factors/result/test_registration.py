"""Tracker-frame registration: the 8-key factor's Jacobians, hand-eye start, and accuracy vs base-frame data."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from factors.problem.tracker_frame import KEY_BASE_T_TRACKER, KEY_PLATFORM_T_TARGET, TrackerFrameProblem, gauge_matrix
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.metrics import commanded_pose_errors
from kinematics.parameters import ParameterLayout
from kinematics.session import Session
from kinematics.simulate import add_measurement_noise, noise_for_level, simulate_campaign
from kinematics.transforms import hand_eye, matrix_pose, pose_matrix

PAPER = PRESETS["paper"]


def _random_pose(rng, translation_mm, angle_rad):
    return np.r_[rng.uniform(-translation_mm, translation_mm, 3), rng.uniform(-angle_rad, angle_rad, 3)]


def _tracker_campaign(seed, impulse_probability=0.05):
    """A campaign of the accuracy protocol whose truth satisfies the gauge, measured by a tracker placed at random."""
    rng = np.random.default_rng(seed)
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), seed=seed, impulse_probability=0)
    C = gauge_matrix(PAPER.geometry, ParameterLayout())
    theta = c.true_parameters - C.T @ np.linalg.solve(C @ C.T, C @ c.true_parameters)
    truth = PAPER.geometry.with_parameters(theta)
    legs = leg_lengths(truth, c.calibration_poses)
    X = pose_matrix(np.r_[2000.0, -1500.0, 3000.0, 0.0, 0.0, 0.0][None] + _random_pose(rng, 300, 3.0)[None])[0]
    Y = pose_matrix(np.r_[0.0, 0.0, -150.0, 0.0, 0.0, 0.0][None] + _random_pose(rng, 50, 0.5)[None])[0]
    M_true = np.linalg.inv(X) @ pose_matrix(c.calibration_poses) @ Y
    noise = c.session.noise
    noisy_tracker, _ = add_measurement_noise(
        matrix_pose(M_true), noise, np.random.default_rng(seed + 1), impulse_probability
    )
    noisy_base, _ = add_measurement_noise(
        c.calibration_poses, noise, np.random.default_rng(seed + 1), impulse_probability
    )
    tracker = Session(PAPER.geometry, noise, legs, noisy_tracker, frame="tracker")
    base = Session(PAPER.geometry, noise, legs, noisy_base)
    return tracker, base, truth, theta, X, Y, c.validation_poses


def test_hand_eye_recovers_the_placement_from_exact_poses():
    tracker, _, truth, _, X, Y, _ = _tracker_campaign(3)
    from kinematics.forward import forward_kinematics

    P = pose_matrix(forward_kinematics(truth, tracker.leg_lengths).poses)
    M = np.linalg.inv(X) @ P @ Y
    X0, Y0 = hand_eye(P, M)
    np.testing.assert_allclose(X0, X, atol=1e-6)
    np.testing.assert_allclose(Y0, Y, atol=1e-6)


def test_tracker_factor_jacobians_match_numerical_derivatives(rng):
    from gtsam.utils.numerical_derivative import numericalDerivative11

    from factors.problem.core import State
    from factors.solve.leg_factor import PARAMETERS_KEY, BatchEvaluator, leg_length_factor

    tracker, *_ = _tracker_campaign(4)
    problem = TrackerFrameProblem(tracker, ParameterLayout(), None)
    ones = np.ones((tracker.n_samples, 6))
    evaluator = BatchEvaluator(problem, problem.preconditioner(problem.initial_state(), ones))
    evaluator.set_weights(rng.uniform(0.2, 1.0, (tracker.n_samples, 6)))  # weights must flow into both
    factor = leg_length_factor(evaluator, 0, gtsam.noiseModel.Unit.Create(6))
    X = gtsam.Pose3(pose_matrix(_random_pose(rng, 2000, 3.0)[None])[0])
    Y = gtsam.Pose3(pose_matrix(_random_pose(rng, 100, 0.5)[None])[0])
    values = evaluator.values(State(rng.uniform(-1, 1, 42), (X, Y)))
    A, _ = factor.linearize(values).jacobian()
    for j, key in enumerate([PARAMETERS_KEY, KEY_BASE_T_TRACKER, KEY_PLATFORM_T_TARGET]):

        def error(x, key=key):
            v = gtsam.Values(values)
            v.update(key, x)
            return factor.unwhitenedError(v)

        pose = key in (KEY_BASE_T_TRACKER, KEY_PLATFORM_T_TARGET)
        x0 = values.atPose3(key) if pose else values.atVector(key)
        numeric = numericalDerivative11(error, x0, delta=1e-6)
        m = evaluator.T.shape[1]  # the parameters less the frame's gauge directions
        cols = slice(0, m) if j == 0 else slice(m + 6 * (j - 1), m + 6 * j)
        np.testing.assert_allclose(A[:, cols], numeric, atol=2e-4 * np.abs(numeric).max() + 1e-6)


def tracker_frame_errors(model, X_est, Y_est, truth, X, Y, targets):
    """Command accuracy as the tracker sees it: target poses of the target in the tracker frame,
    commanded through the estimated registration and model, reached by the true machine.

    Gauge-invariant: a rigid redefinition of the base (or platform) frame moves the joints and
    X (or Y) together and cancels here."""
    from kinematics.forward import forward_kinematics
    from kinematics.metrics import pose_errors

    M_target = np.linalg.inv(X) @ pose_matrix(targets) @ Y
    commanded = matrix_pose(X_est @ M_target @ np.linalg.inv(Y_est))
    reached = forward_kinematics(truth, leg_lengths(model, commanded), initial=commanded).poses
    M_reached = np.linalg.inv(X) @ pose_matrix(reached) @ Y
    return pose_errors(matrix_pose(M_reached), matrix_pose(M_target))


def _registration(result):
    return result.registration.base_T_tracker, result.registration.platform_T_target


@pytest.mark.slow
def test_tracker_frame_data_reach_the_accuracy_of_base_frame_data():
    errors = {"tracker": [], "base": [], "tracker_base_frame": []}
    for seed in range(6):
        tracker, base, truth, _, X, Y, targets = _tracker_campaign(100 + seed)
        r_tracker = calibrate(tracker)
        r_base = calibrate(base)
        assert r_tracker.converged and r_tracker.registration is not None
        X_est, Y_est = _registration(r_tracker)
        errors["tracker"].append(tracker_frame_errors(r_tracker.model, X_est, Y_est, truth, X, Y, targets)[0].mean())
        errors["base"].append(tracker_frame_errors(r_base.model, X, Y, truth, X, Y, targets)[0].mean())
        errors["tracker_base_frame"].append(commanded_pose_errors(r_tracker.model, truth, targets)[0].mean())
        # the placement of the tracker lies within its reported uncertainty
        xi = gtsam.Pose3.Logmap(gtsam.Pose3(X).between(gtsam.Pose3(X_est)))
        cov = r_tracker.registration.base_T_tracker_covariance
        assert xi @ np.linalg.solve(cov, xi) < 22.5  # chi2(6) 99.9 %
    assert np.mean(errors["tracker"]) < 1.2 * np.mean(errors["base"]), errors


def test_tracker_session_document_result_report_and_validation(tmp_path):
    import json
    import subprocess
    import sys

    from app.web.report import render_report

    tracker, _, truth, _, X, Y, targets = _tracker_campaign(7)
    doc = tracker.to_dict()
    assert doc["frame"] == "tracker" and Session.from_dict(doc).frame == "tracker"
    (tmp_path / "s.json").write_text(json.dumps(doc))
    # a tracker-frame validation session of the same machine
    M_val = np.linalg.inv(X) @ pose_matrix(targets) @ Y
    val = replace(tracker, leg_lengths=leg_lengths(truth, targets), poses=matrix_pose(M_val))
    (tmp_path / "v.json").write_text(json.dumps(val.to_dict()))
    p = subprocess.run(
        [sys.executable, "-m", "app", "calibrate", "s.json", "-o", "r.json", "--validation", "v.json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    result = json.loads((tmp_path / "r.json").read_text())
    assert set(result["registration"]) >= {"base_T_tracker", "platform_T_target", "gauge"}
    assert np.array(result["registration"]["base_T_tracker_covariance"]).shape == (6, 6)
    # measured validation through the estimated registration: FK of the legs lands on the measured poses
    assert result["validation"]["basis"] == "measured" and result["validation"]["position_mm"]["mean"] < 0.05
    from factors.result.document import CalibrationResult

    assert "base_T_tracker" in render_report(CalibrationResult.from_dict(result))


def test_too_few_tracker_samples_is_an_input_error():
    from kinematics.errors import InputError

    tracker, *_ = _tracker_campaign(9)
    few = replace(tracker, leg_lengths=tracker.leg_lengths[:3], poses=tracker.poses[:3])
    with pytest.raises(InputError, match="at least 9"):  # 42 free unknowns (the gauge holds 12) + 10 redundant
        calibrate(few)


def test_reregistration_recovers_a_moved_tracker_within_its_covariance():
    from factors.result.registration import reregister
    from kinematics.transforms import invert

    tracker, _, truth, _, X, Y, targets = _tracker_campaign(3)
    r = calibrate(tracker)
    X2 = pose_matrix(np.r_[200.0, -100.0, 50.0, 0.02, -0.01, 0.03][None])[0] @ X
    M2 = invert(X2) @ pose_matrix(targets) @ Y
    noisy, _ = add_measurement_noise(matrix_pose(M2), tracker.noise, np.random.default_rng(9), 0.05)
    fit = reregister(r, replace(tracker, leg_lengths=leg_lengths(truth, targets), poses=noisy))
    assert fit.leg_rms_before_mm > 10.0 > 0.1 > fit.leg_rms_after_mm
    xi = gtsam.Pose3.Logmap(gtsam.Pose3(X2).between(gtsam.Pose3(fit.registration.base_T_tracker)))
    # the covariance includes the model's own uncertainty pushed through: the truth lies within it
    assert xi @ np.linalg.solve(fit.registration.base_T_tracker_covariance, xi) < 22.5  # chi2(6) 99.9 %
