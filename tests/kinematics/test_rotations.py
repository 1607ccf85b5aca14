import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from kinematics.rotations import geodesic_angle, matrix_to_rpy, poses_deg_to_rad, poses_rad_to_deg, rpy_to_matrix


def test_matches_gtsam_ypr(rng):
    for roll, pitch, yaw in rng.uniform(-3, 3, (50, 3)) * np.array([1, 0.5, 1]):
        expected = gtsam.Rot3.Ypr(yaw, pitch, roll).matrix()
        np.testing.assert_allclose(rpy_to_matrix(np.array([roll, pitch, yaw])), expected, atol=1e-14)


def test_matches_scipy_zyx(rng):
    rpy = rng.uniform(-1.5, 1.5, (100, 3))
    expected = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(rpy_to_matrix(rpy), expected, atol=1e-14)


def test_matrix_to_rpy_round_trip(rng):
    rpy = rng.uniform(-1, 1, (200, 3)) * np.array([3.1, 1.5, 3.1])
    np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-12)


def test_geodesic_angle_exact_for_known_rotations():
    for angle in (1e-12, 1e-9, 1e-6, 0.1, 1.0, 3.0):
        R = Rotation.from_rotvec(angle * np.array([0.6, 0.0, 0.8])).as_matrix()
        # relative precision kept even far below sqrt(machine eps)
        assert abs(geodesic_angle(np.eye(3), R) - angle) <= 1e-10 * angle + 1e-15


def test_geodesic_angle_is_symmetric_and_batched(rng):
    A = rpy_to_matrix(rng.uniform(-1, 1, (20, 3)))
    B = rpy_to_matrix(rng.uniform(-1, 1, (20, 3)))
    np.testing.assert_allclose(geodesic_angle(A, B), geodesic_angle(B, A), atol=1e-13)
    np.testing.assert_allclose(geodesic_angle(A, A), 0.0, atol=1e-15)


def test_degree_conversion_round_trip():
    q = np.array([[1.0, 2.0, 564.0, 5.0, -5.0, 2.5]])
    np.testing.assert_allclose(poses_rad_to_deg(poses_deg_to_rad(q)), q, atol=1e-13)
    assert poses_deg_to_rad(q)[0, 3] == np.deg2rad(5.0)
