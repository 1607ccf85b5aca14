import numpy as np
import pytest

from kinematics.metrics import commanded_pose_errors, pose_errors, summarize
from kinematics.rotations import matrix_to_rpy, rpy_to_matrix


def test_pose_errors_of_known_offsets():
    a = np.array([[0.0, 0.0, 564.0, 0.0, 0.0, 0.0]])
    b = a.copy()
    b[0, :3] += [3.0, 4.0, 0.0]
    b[0, 5] = np.deg2rad(0.01)  # pure yaw: angle equals the yaw difference
    pos, ang = pose_errors(a, b)
    assert pos[0] == pytest.approx(5.0)
    assert np.rad2deg(ang[0]) == pytest.approx(0.01, rel=1e-9)


def test_angle_of_composed_rotation():
    base = np.array([0.02, -0.03, 0.04])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    angle = 1e-4
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    delta = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    other = matrix_to_rpy(rpy_to_matrix(base) @ delta)
    _, ang = pose_errors(np.r_[0, 0, 0, base][None], np.r_[0, 0, 0, other][None])
    assert ang[0] == pytest.approx(angle, rel=1e-8)


def test_commanded_errors_vanish_for_the_true_model(paper, rng):
    truth = paper.geometry.with_parameters(rng.uniform(-1, 1, 42))
    targets = paper.geometry.home_pose + rng.uniform(-1, 1, (20, 6)) * np.r_[50, 50, 50, np.deg2rad([5, 5, 5])]
    pos, ang = commanded_pose_errors(truth, truth, targets)
    assert pos.max() < 1e-9 and ang.max() < 1e-11
    pos_nominal, _ = commanded_pose_errors(paper.geometry, truth, targets)
    assert pos_nominal.mean() > 0.3  # U(-1, 1) mm errors move the platform by ~mm


def test_summary_block():
    s = summarize(np.array([1.0, 3.0]), np.deg2rad(np.array([0.1, 0.3])))
    assert s["position_mm"] == {"mean": 2.0, "max": 3.0}
    assert s["orientation_deg"]["max"] == pytest.approx(0.3)
