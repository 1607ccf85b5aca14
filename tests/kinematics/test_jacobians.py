import numpy as np

from kinematics.geometry import N_PARAMS
from kinematics.inverse import leg_lengths
from kinematics.jacobians import dl_dleg_parameters, dl_dq, dl_dtheta
from kinematics.leg_residual import SampleArrays, leg_residual_and_jacobian
from tests.conftest import central_difference, workspace_poses

# Central differences with h = 1e-6 on ~600 mm legs: truncation ~h^2 * 1e-3,
# rounding ~1e-13 / h = 1e-7; 1e-6 relative to entries of order 1-300 is safe.
ATOL = 1e-6


def test_dl_dq_against_central_differences(paper, rng):
    g = paper.geometry.with_parameters(rng.uniform(-1, 1, N_PARAMS))
    for q in workspace_poses(paper, 20, rng, scale=1.2):
        numeric = central_difference(lambda x, g=g: leg_lengths(g, x), q, 1e-6)
        np.testing.assert_allclose(dl_dq(g, q)[0], numeric, atol=ATOL, rtol=1e-7)


def test_dl_dtheta_against_central_differences(paper, rng):
    theta0 = rng.uniform(-1, 1, N_PARAMS)
    for q in workspace_poses(paper, 10, rng):
        numeric = central_difference(lambda t, q=q: leg_lengths(paper.geometry.with_parameters(t), q), theta0, 1e-6)
        analytic = dl_dtheta(paper.geometry.with_parameters(theta0), q)[0]
        np.testing.assert_allclose(analytic, numeric, atol=ATOL)


def test_per_leg_block_matches_full(paper, rng):
    poses = workspace_poses(paper, 5, rng)
    G = dl_dleg_parameters(paper.geometry, poses)
    J = dl_dtheta(paper.geometry, poses)
    for i in range(6):
        np.testing.assert_array_equal(J[:, i, 7 * i : 7 * i + 7], G[:, i])
        mask = np.ones(42, bool)
        mask[7 * i : 7 * i + 7] = False
        assert not J[:, i, mask].any()


def test_residual_jacobian_against_central_differences(paper, rng):
    poses = workspace_poses(paper, 4, rng)
    legs = leg_lengths(paper.geometry.with_parameters(rng.uniform(-1, 1, 42)), poses)
    arrays = SampleArrays.build(paper.geometry, legs, poses)
    theta0 = rng.uniform(-1, 1, (6, 7))
    _, G = leg_residual_and_jacobian(
        arrays.R, arrays.offset_vectors, arrays.length_offsets, arrays.measured_lengths, theta0
    )
    for i in range(6):

        def residual_leg_i(t, i=i):
            theta = theta0.copy()
            theta[i] = t
            r, _ = leg_residual_and_jacobian(
                arrays.R, arrays.offset_vectors, arrays.length_offsets, arrays.measured_lengths, theta, False
            )
            return r[:, i]

        numeric = central_difference(residual_leg_i, theta0[i], 1e-6)
        np.testing.assert_allclose(G[:, i, :], numeric, atol=ATOL)


def test_residual_jacobian_with_scale_errors(paper, rng):
    """The 48-parameter model: an eighth column d r_i / d ds_i, and nominal scales other than 1."""
    from kinematics.geometry import Geometry

    g = paper.geometry
    nominal = Geometry(
        g.platform_joints, g.base_joints, g.length_offsets, g.home_height, 1 + rng.uniform(-1e-3, 1e-3, 6)
    )
    poses = workspace_poses(paper, 4, rng)
    arrays = SampleArrays.build(nominal, leg_lengths(nominal, poses), poses)
    theta0 = np.c_[rng.uniform(-1, 1, (6, 7)), rng.uniform(-1e-3, 1e-3, 6)]

    def residuals(theta):
        r, _ = leg_residual_and_jacobian(
            arrays.R,
            arrays.offset_vectors,
            arrays.length_offsets,
            arrays.measured_lengths,
            theta,
            False,
            arrays.length_scales,
        )
        return r

    _, G = leg_residual_and_jacobian(
        arrays.R,
        arrays.offset_vectors,
        arrays.length_offsets,
        arrays.measured_lengths,
        theta0,
        True,
        arrays.length_scales,
    )
    for i in range(6):

        def leg_i(t, i=i):
            theta = theta0.copy()
            theta[i] = t
            return residuals(theta)[:, i]

        numeric = central_difference(leg_i, theta0[i], 1e-7)
        np.testing.assert_allclose(G[:, i, :], numeric, atol=1e-5, rtol=1e-6)
    # the model with these parameters commands exactly what the residual says
    model = nominal.with_parameters(theta0.reshape(-1))
    np.testing.assert_allclose(residuals(theta0), arrays.measured_lengths - leg_lengths(model, poses), atol=1e-9)


def test_scaled_geometry_round_trip(paper, rng):
    theta = np.zeros(48)
    theta.reshape(6, 8)[:, 7] = rng.uniform(-1e-3, 1e-3, 6)
    g = paper.geometry.with_parameters(theta)
    assert np.all(g.length_scales != 1.0) and "length_scales" in g.to_dict()
    from kinematics.forward import forward_kinematics
    from kinematics.geometry import Geometry

    assert Geometry.from_dict(g.to_dict()).length_scales.tolist() == g.length_scales.tolist()
    poses = workspace_poses(paper, 200, rng)
    fk = forward_kinematics(g, leg_lengths(g, poses))
    assert fk.converged.all() and np.abs(fk.poses - poses).max() < 1e-9
    J = dl_dq(g, poses[:3])
    for k, q in enumerate(poses[:3]):
        np.testing.assert_allclose(J[k], central_difference(lambda x: leg_lengths(g, x), q, 1e-6), atol=ATOL)
