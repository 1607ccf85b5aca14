"""Cramer-Rao bound of a calibration design, and the validation error it implies.

For the pose-measurement model, whitened leg residuals ``e = W r`` are N(0, I)
with ``de/dtheta = W G`` (G the leg-parameter Jacobian), so the Fisher
information of the 42 parameters is ``F = sum_n G_n^T W_n^T W_n G_n`` (1/mm^2).
Any unbiased estimator has covariance >= F^{-1}. A parameter error ``d``
moves the pose the true machine reaches for a commanded target by
``dq = J_q^{-1} G d`` (to first order), which gives the bound on the
validation errors.
"""

from __future__ import annotations

import numpy as np

from kinematics.geometry import Geometry
from kinematics.jacobians import dl_dq, dl_dtheta
from kinematics.leg_noise import whitening_matrices
from kinematics.session import Noise


def fisher_information(geometry: Geometry, poses: np.ndarray, noise: Noise) -> np.ndarray:
    """(42, 42) Fisher information (1/mm^2) of measured poses ``poses`` (N, 6; mm, rad)."""
    W = whitening_matrices(geometry, poses, noise)
    A = W @ dl_dtheta(geometry, poses)  # (N, 6, 42)
    A = A.reshape(-1, A.shape[-1])
    return A.T @ A


def bayesian_covariance(
    geometry: Geometry, poses: np.ndarray, noise: Noise, prior_sigmas: np.ndarray | float
) -> np.ndarray:
    """(42, 42) posterior covariance bound ``(F + P)^-1`` (mm^2) with zero-mean priors of 1-sigma ``prior_sigmas``.

    The Bayesian Cramer-Rao bound: no estimator using the same prior does better on average.
    """
    F = fisher_information(geometry, poses, noise)
    sigmas = np.broadcast_to(np.asarray(prior_sigmas, dtype=float), (F.shape[0],))
    return np.linalg.inv(F + np.diag(1.0 / sigmas**2))


def pose_sensitivity(geometry: Geometry, targets: np.ndarray) -> np.ndarray:
    """(N, 6, 42) first-order change of the reached pose per parameter error.

    Commanding with a model that differs from the machine by ``d`` (mm) makes
    the machine reach ``target + S d`` (mm, rad): from ``l = l_true(q_reached)``.
    """
    J_q = dl_dq(geometry, targets)
    return -np.linalg.solve(J_q, dl_dtheta(geometry, targets))


def expected_validation_errors(
    geometry: Geometry,
    targets: np.ndarray,
    covariance: np.ndarray,
    n_draws: int = 4000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Expected position (mm) and orientation (rad) error at each target.

    Draws parameter errors from N(0, covariance) (seeded) and pushes them
    through :func:`pose_sensitivity`; returns the mean position norm and the
    mean rotation angle per target.

    Args:
        geometry: the machine (truth or nominal: first order, same to ~0.2 %).
        targets: (N, 6) target poses (mm, rad).
        covariance: (42, 42) parameter covariance, mm^2.
        n_draws: Monte Carlo draws (the mean of a norm has no closed form).
        seed: for the draws.

    Returns:
        ((N,) mm, (N,) rad).
    """
    S = pose_sensitivity(geometry, targets)
    rng = np.random.default_rng(seed)
    evals, evecs = np.linalg.eigh(0.5 * (covariance + covariance.T))
    root = evecs * np.sqrt(np.clip(evals, 0.0, None))
    d = rng.standard_normal((n_draws, covariance.shape[0])) @ root.T  # (D, 42)
    dq = np.einsum("nij,dj->ndi", S, d)  # (N, D, 6)
    position = np.linalg.norm(dq[..., :3], axis=-1).mean(axis=1)
    # Small rotations: the angle is the norm of the rotation vector, which for
    # ZYX increments is |E(q) d_angles| with E the angular-velocity map.
    E = _euler_rate_matrix(targets[:, 3:])
    omega = np.einsum("nij,ndj->ndi", E, dq[..., 3:])
    angle = np.linalg.norm(omega, axis=-1).mean(axis=1)
    return position, angle


def _euler_rate_matrix(rpy: np.ndarray) -> np.ndarray:
    """(N, 3, 3) map from ZYX angle increments [droll, dpitch, dyaw] to the world-frame rotation vector."""
    pitch, yaw = rpy[:, 1], rpy[:, 2]
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    E = np.zeros((rpy.shape[0], 3, 3))
    # omega = Rz Ry e_x droll + Rz e_y dpitch + e_z dyaw
    E[:, 0, 0], E[:, 1, 0], E[:, 2, 0] = cy * cp, sy * cp, -sp
    E[:, 0, 1], E[:, 1, 1] = -sy, cy
    E[:, 2, 2] = 1.0
    return E


def condition_pose_sensitivity(
    geometry: Geometry, layout, theta: np.ndarray, targets: np.ndarray, features: np.ndarray | None
) -> np.ndarray:
    """(N, 6, n_params) first-order change of the reached pose per error of every parameter of ``layout``.

    As :func:`pose_sensitivity`, for models with condition terms: ``features`` (N, 3) are the
    targets' condition features (:func:`kinematics.conditions.condition_features`), ``theta``
    the model's full parameter vector (the point of linearisation) and ``geometry`` the nominal; the backlash
    term's approach directions are those of the targets commanded in order.
    """
    from kinematics.leg_residual import SampleArrays, leg_residual_and_jacobian, stacked_jacobian
    from kinematics.leg_terms import basis_of_targets

    a = SampleArrays.build(geometry, np.zeros((targets.shape[0], 6)), targets)
    model = geometry.with_parameters(layout.static_part(theta))
    _, G = leg_residual_and_jacobian(
        a.R,
        a.offset_vectors,
        a.length_offsets,
        a.measured_lengths,
        layout.blocks(theta),
        True,
        a.length_scales,
        layout,
        features,
        basis_of_targets(layout, model, targets),
    )
    return np.linalg.solve(dl_dq(model, targets), stacked_jacobian(G))


def expected_command_errors(sensitivity: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expected squared command errors per target from a sensitivity (N, 6, n) and covariance (n, n).

    Returns:
        ((N,) E|d position|^2 mm^2, (N,) E|d orientation angles|^2 rad^2), exact (no draws).
    """
    SC = sensitivity @ covariance
    second = np.einsum("nij,nij->ni", SC, sensitivity)  # (N, 6) variances of each pose component
    return second[:, :3].sum(axis=1), second[:, 3:].sum(axis=1)
