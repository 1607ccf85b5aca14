import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11

from factors.options import CalibrationOptions
from factors.problem.base_frame import BaseFrameProblem
from factors.problem.core import State
from factors.problem.normal_equations import dense_jacobian
from factors.problem.priors import prior_sigmas_for
from factors.solve.leg_factor import PARAMETERS_KEY, BatchEvaluator, build_graph
from kinematics.parameters import ParameterLayout
from kinematics.simulate import noise_for_level, simulate_campaign


def evaluator_of(problem) -> BatchEvaluator:
    """The pipeline's evaluator: preconditioned by the information at the start, unit weights."""
    start = problem.initial_state()
    return BatchEvaluator(problem, problem.preconditioner(start, np.ones((problem.n_samples, 6))))


class Graph:
    """A problem's factor graph with the conversions the tests need."""

    def __init__(self, session, prior_sigma_mm=10.0, scale_factors=False):
        layout = ParameterLayout(scale_factors=scale_factors)
        options = CalibrationOptions(prior_sigma_mm=prior_sigma_mm, scale_factors=scale_factors)
        self.problem = BaseFrameProblem(session, layout, prior_sigmas_for(layout, options))
        self.session = session
        self.n_params = layout.n_params
        self.evaluator = evaluator_of(self.problem)
        self.T = self.evaluator.T
        self.graph = build_graph(self.evaluator)

    def set_weights(self, weights):
        self.evaluator.set_weights(weights)

    def values_from_theta(self, theta):
        return self.evaluator.values(State(np.asarray(theta, dtype=float)))

    def theta_from_values(self, values):
        return self.evaluator.state(values).theta

    def linearize(self, theta):
        """Unweighted whitened residuals (N, 6) and their Jacobian (N, 6, n) in theta."""
        ev = self.problem.evaluate(State(np.asarray(theta, dtype=float)))
        return self.problem.whiten(ev.r), dense_jacobian(self.problem.W, ev.G, None)


def numerical_jacobian(factor, values, delta=1e-3):
    """GTSAM's central differences of the factor's error in the preconditioned parameters phi (about posterior
    sigmas: a step of 1e-3 has truncation error ~1e-9; rounding, ~1e-11 / delta, wins below 1e-4)."""

    def error(phi):
        v = gtsam.Values()
        v.insert(PARAMETERS_KEY, phi)
        return factor.unwhitenedError(v)

    return numericalDerivative11(error, values.atVector(PARAMETERS_KEY), delta=delta)


def assert_factor_matches_numerical_derivative(problem, theta, sample, delta=1e-3, atol=1e-6, rtol=1e-7):
    """The GTSAM factor of ``sample`` against GTSAM's central differences in the preconditioned variables."""
    evaluator = evaluator_of(problem)
    factor = build_graph(evaluator).at(sample)
    values = evaluator.values(State(theta))
    A, _ = factor.linearize(values).jacobian()
    np.testing.assert_allclose(A, numerical_jacobian(factor, values, delta), atol=atol, rtol=rtol)


def _graph(paper, leg_sigma=0.0):
    c = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=8, seed=3)
    session = c.session
    if leg_sigma:
        from dataclasses import replace

        session = replace(session, noise=replace(session.noise, leg_length_mm=leg_sigma))
    # with priors the preconditioner is well scaled in every direction (without them 8 samples leave directions
    # only its floor scales, and central differences in phi of 1e-6 then move theta by ~1 mm)
    return Graph(session, prior_sigma_mm=10.0)


def test_factor_jacobians_match_gtsam_numerical_derivative(paper, rng):
    cal = _graph(paper)
    cal.set_weights(rng.uniform(0.2, 1.0, (8, 6)))  # weights must flow into both
    theta = rng.uniform(-1, 1, (6, 7))
    values = cal.values_from_theta(theta.reshape(-1))
    for n in range(3):
        factor = cal.graph.at(n)
        linear = factor.linearize(values)
        A, b = linear.jacobian()
        np.testing.assert_allclose(-b, factor.unwhitenedError(values), atol=1e-12)
        # measured 1.5e-8 at delta 1e-3 (entries up to ~0.4)
        np.testing.assert_allclose(A, numerical_jacobian(factor, values), atol=1e-6, rtol=1e-7)


def test_vectorised_linearisation_matches_factors(paper, rng):
    cal = _graph(paper, leg_sigma=0.01)
    theta = rng.uniform(-1, 1, 42)
    e, J = cal.linearize(theta)
    values = cal.values_from_theta(theta)
    np.testing.assert_allclose(cal.theta_from_values(values), theta, atol=1e-12)
    for n in range(cal.session.n_samples):
        factor = cal.graph.at(n)
        np.testing.assert_allclose(factor.unwhitenedError(values), e[n], atol=1e-12)
        A, _ = factor.linearize(values).jacobian()
        # factor Jacobians are with respect to phi = T^-1 theta
        np.testing.assert_allclose(A, J[n] @ cal.T, atol=1e-10)


def test_preconditioned_parameters_have_unit_information(paper):
    # LM's damping sees every direction alike: in phi the parameters' information is the identity
    cal = Graph(simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), 40, seed=5).session)
    start = cal.problem.initial_state()
    H = cal.problem.information(start, np.ones((40, 6)))[0]
    np.testing.assert_allclose(cal.T.T @ H @ cal.T, np.eye(42), atol=1e-8)
    assert np.linalg.cond(H) > 1e6  # what the preconditioning removes


def test_whitening_turns_leg_covariance_into_identity(paper):
    from kinematics.leg_noise import leg_covariances, whitening_matrices

    c = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=5, seed=1)
    from dataclasses import replace

    noise = replace(c.session.noise, leg_length_mm=0.02)
    W = whitening_matrices(paper.geometry, c.session.poses, noise)
    C = leg_covariances(paper.geometry, c.session.poses, noise)
    np.testing.assert_allclose(W @ C @ np.swapaxes(W, 1, 2), np.broadcast_to(np.eye(6), C.shape), atol=1e-10)


def test_graph_has_one_variable_whatever_the_sample_count(paper):
    cal = _graph(paper)
    keys = set()
    for n in range(cal.graph.size()):
        keys.update(cal.graph.at(n).keys())
    assert keys == {PARAMETERS_KEY}
    assert isinstance(cal.graph.at(0), gtsam.CustomFactor)


def test_factor_jacobians_with_scale_errors(paper, rng):
    c = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=8, seed=4)
    cal = Graph(c.session, prior_sigma_mm=10.0, scale_factors=True)
    assert cal.n_params == 48 and cal.T.shape == (48, 48)
    theta = np.c_[rng.uniform(-1, 1, (6, 7)), rng.uniform(-1e-3, 1e-3, 6)].reshape(-1)
    values = cal.values_from_theta(theta)
    e, J = cal.linearize(theta)
    for n in range(3):
        factor = cal.graph.at(n)
        A, _ = factor.linearize(values).jacobian()
        np.testing.assert_allclose(factor.unwhitenedError(values), e[n], atol=1e-12)
        np.testing.assert_allclose(A, J[n] @ cal.T, atol=1e-9)
        np.testing.assert_allclose(A, numerical_jacobian(factor, values), atol=1e-6, rtol=1e-6)


def _reference_residual(geometry, legs_mm, pose, theta_blocks):
    """Leg residuals (6,) of one sample, written from docs/formats.md alone (scipy rotations, a plain loop):
    ``l_i - (|t + R (p_i + dp_i) - (b_i + db_i)| - offset_i - dl_i) / s_i``, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    from scipy.spatial.transform import Rotation

    roll, pitch, yaw = pose[3:]
    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    out = np.empty(6)
    for i in range(6):
        dp, dl, db = theta_blocks[i][0:3], theta_blocks[i][3], theta_blocks[i][4:7]
        leg = pose[:3] + R @ (geometry.platform_joints[i] + dp) - (geometry.base_joints[i] + db)
        commanded = (np.sqrt(leg @ leg) - geometry.length_offsets[i] - dl) / geometry.length_scales[i]
        out[i] = legs_mm[i] - commanded
    return out


def test_factor_matches_an_independent_per_sample_reference(paper, rng):
    # as GTSAM's test_custom_factor.py checks a CustomFactor against a built-in factor: the factor's
    # residual and Jacobian against a reference that shares none of kinematics/leg_residual.py's code
    cal = _graph(paper)
    theta = rng.uniform(-1, 1, (6, 7))
    values = cal.values_from_theta(theta.reshape(-1))
    M = cal.evaluator.M
    for n in range(cal.session.n_samples):
        legs, pose = cal.session.leg_lengths[n], cal.session.poses[n]
        raw = np.linalg.solve(M[n], cal.graph.at(n).unwhitenedError(values))
        np.testing.assert_allclose(raw, _reference_residual(paper.geometry, legs, pose, theta), atol=1e-9)
        A, _ = cal.graph.at(n).linearize(values).jacobian()
        analytic = np.linalg.solve(M[n], A @ np.linalg.inv(cal.T))  # d raw / d theta

        def reference(x, legs=legs, pose=pose):
            return _reference_residual(paper.geometry, legs, pose, x.reshape(6, 7))

        from tests.conftest import central_difference

        # central differences of ~600 mm legs at 1e-5 mm: rounding ~1e-11 / 1e-5, a 1e-6 tolerance is 100x that
        np.testing.assert_allclose(analytic, central_difference(reference, theta.reshape(-1), 1e-5), atol=1e-6)
