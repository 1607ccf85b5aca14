"""Tracker-frame registration: calibrate from poses a tracker measures in its own frame.

A laser tracker or camera measures ``tracker_T_target`` (``M_k``) of a target on
the platform. With the unknowns ``X = base_T_tracker`` and ``Y =
platform_T_target`` (``gtsam.Pose3`` variables, so the graph stays small),
the platform pose is ``base_T_platform = X M_k Y^-1``. Each sample's factor
connects the six leg variables, X and Y.

Gauge: moving the base frame rigidly (base joints and X together) or the
platform frame (platform joints and Y together) leaves every leg length
unchanged: 12 directions no data can fix. subcal defines both frames by the
nominal joints: ``sum_i db_i = 0``, ``sum_i b_i x db_i = 0``, ``sum_i dp_i = 0``,
``sum_i p_i x dp_i = 0`` (the joints' centroid and mean orientation stay the
nominal's), imposed by a linear factor of 1e-3 mm sigma. Parameters, X, Y
and their covariances are reported in that gauge.

Procedure: (1) hand-eye initialisation of X and Y from the nominal model's FK
of the commanded legs; (2) the measurements are mapped into the base frame
with that guess and calibrated by the base-frame robust solver, which gives
the starting parameters and the per-component outlier weights; (3) GTSAM LM
solves the joint graph (legs, X, Y, priors, gauge), measurement noise
whitened through ``d l / d M`` (tracker-frame components); (4) Marginals.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial
from typing import Any

import gtsam
import numpy as np

from factors.graph import CalibrationGraph
from factors.leg_factor import LEG_KEYS
from factors.solver import MIN_SAMPLES, CalibrationOptions, CalibrationResult, calibrate, lm_params
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import N_LEGS, PARAMS_PER_LEG, Geometry
from kinematics.leg_noise import whitening_from_jacobians
from kinematics.leg_residual import leg_residual_and_jacobian
from kinematics.rotations import matrix_to_rpy, poses_rad_to_deg, rpy_to_matrix
from kinematics.session import Session

KEY_X = gtsam.symbol("x", 0)  # base_T_tracker
KEY_Y = gtsam.symbol("y", 0)  # platform_T_target
GAUGE_SIGMA_MM = 1e-3


def pose_matrix(poses: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous transforms of (N, 6) poses (mm, rad)."""
    T = np.zeros((len(poses), 4, 4))
    T[:, :3, :3] = rpy_to_matrix(poses[:, 3:])
    T[:, :3, 3] = poses[:, :3]
    T[:, 3, 3] = 1.0
    return T


def matrix_pose(T: np.ndarray) -> np.ndarray:
    """(..., 6) poses (mm, rad) of (..., 4, 4) transforms."""
    return np.concatenate([T[..., :3, 3], matrix_to_rpy(T[..., :3, :3])], axis=-1)


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum |a_k - R b_k|^2 for (N, 3) vectors."""
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def hand_eye(P: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X, Y (4x4) with ``P_k ~ X M_k Y^-1`` for (N, 4, 4) platform poses P and measurements M.

    Pairs with the first sample give ``A Y = Y B`` (``A = P_0^-1 P_k``,
    ``B = M_0^-1 M_k``): the rotation from the rotation vectors (Kabsch), the
    translation by least squares; then X averaged over the samples.
    """
    from scipy.spatial.transform import Rotation

    A = np.linalg.inv(P[0]) @ P[1:]
    B = np.linalg.inv(M[0]) @ M[1:]
    a = Rotation.from_matrix(A[:, :3, :3]).as_rotvec()
    b = Rotation.from_matrix(B[:, :3, :3]).as_rotvec()
    R_Y = _kabsch(a, b)
    lhs = (A[:, :3, :3] - np.eye(3)).reshape(-1, 3)
    rhs = (np.einsum("ij,nj->ni", R_Y, B[:, :3, 3]) - A[:, :3, 3]).reshape(-1)
    t_Y = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    Y = np.eye(4)
    Y[:3, :3], Y[:3, 3] = R_Y, t_Y
    Xs = P @ Y @ np.linalg.inv(M)
    X = np.eye(4)
    X[:3, :3] = Rotation.from_matrix(Xs[:, :3, :3]).mean().as_matrix()
    X[:3, 3] = Xs[:, :3, 3].mean(axis=0)
    return X, Y


def gauge_matrix(nominal: Geometry) -> np.ndarray:
    """(12, 42) rows fixing the base and platform frames to the nominal joints (mm)."""
    C = np.zeros((12, N_LEGS * PARAMS_PER_LEG))
    rb = np.linalg.norm(nominal.base_joints, axis=1).mean()
    rp = np.linalg.norm(nominal.platform_joints, axis=1).mean()
    for i in range(N_LEGS):
        o = PARAMS_PER_LEG * i
        C[0:3, o + 4 : o + 7] = np.eye(3)
        C[3:6, o + 4 : o + 7] = _skew(nominal.base_joints[i]) / rb
        C[6:9, o : o + 3] = np.eye(3)
        C[9:12, o : o + 3] = _skew(nominal.platform_joints[i]) / rp
    return C / N_LEGS


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _gauge_error(C: np.ndarray, T: np.ndarray, this, values, H) -> np.ndarray:
    phi = np.array([values.atVector(k) for k in LEG_KEYS])
    theta = np.einsum("ijk,ik->ij", T, phi).reshape(-1)
    if H is not None:
        for i in range(N_LEGS):
            block = slice(PARAMS_PER_LEG * i, PARAMS_PER_LEG * (i + 1))
            H[i] = C[:, block] @ T[i]
    return C @ theta


def _tracker_error(k: dict, this, values, H) -> np.ndarray:
    """One tracker-frame sample; ``k`` holds its constants (see ``tracker_factor``)."""
    X = values.atPose3(KEY_X)
    Y = values.atPose3(KEY_Y)
    phi = np.array([values.atVector(key) for key in LEG_KEYS])
    theta = np.einsum("ijk,ik->ij", k["T"], phi)
    XM = X.compose(k["M"])
    bTp = XM.compose(Y.inverse())
    R = bTp.rotation().matrix()
    offsets = bTp.translation() + k["p_nom"] @ R.T - k["b_nom"]
    want = H is not None
    r, G = leg_residual_and_jacobian(R, offsets, k["offsets0"], k["legs"], theta, want)
    W = k["W"]
    if want:
        GT = np.einsum("ij,ijk->ik", G, k["T"])
        blocks = W[:, :, None] * GT[None, :, :]
        for i in range(N_LEGS):
            H[i] = blocks[:, i, :]
        p_cur = k["p_nom"] + theta[:, 0:3]  # platform joints, platform frame
        P = p_cur @ R.T + bTp.translation()
        L = P - (k["b_nom"] + theta[:, 4:7])
        u = L / np.linalg.norm(L, axis=1, keepdims=True)
        R_X = X.rotation().matrix()
        z = (P - X.translation()) @ R_X  # joints in the tracker frame
        w = (p_cur - Y.translation()) @ Y.rotation().matrix()  # joints in the target frame
        R_XM = XM.rotation().matrix()
        dX = np.zeros((N_LEGS, 6))
        dY = np.zeros((N_LEGS, 6))
        for i in range(N_LEGS):
            uX = u[i] @ R_X
            dX[i, :3] = -(uX @ -_skew(z[i]))
            dX[i, 3:] = -uX
            uY = u[i] @ R_XM
            dY[i, :3] = -(uY @ _skew(w[i]))
            dY[i, 3:] = uY
        H[6] = W @ dX
        H[7] = W @ dY
    return W @ r


def tracker_factor(constants: dict) -> gtsam.CustomFactor:
    """The 8-key factor of one tracker-frame sample (six legs, X, Y)."""
    return gtsam.CustomFactor(
        gtsam.noiseModel.Unit.Create(N_LEGS), [*LEG_KEYS, KEY_X, KEY_Y], partial(_tracker_error, constants)
    )


def leg_jacobian_wrt_measurement(
    nominal: Geometry, theta: np.ndarray, X: np.ndarray, Y: np.ndarray, M: np.ndarray
) -> np.ndarray:
    """(N, 6, 6) d(model leg length)/d(measured pose [x, y, z, roll, pitch, yaw] in the tracker frame)."""
    from kinematics.jacobians import dl_dq

    # The measured pose is the platform pose of an equivalent machine whose base is the tracker and
    # whose platform joints are given in the target frame: its dl/dq is exactly what we need.
    g = nominal.with_parameters(theta)
    Xinv = np.linalg.inv(X)
    base_in_tracker = g.base_joints @ Xinv[:3, :3].T + Xinv[:3, 3]
    Yinv = np.linalg.inv(Y)
    joints_in_target = g.platform_joints @ Yinv[:3, :3].T + Yinv[:3, 3]
    equivalent = Geometry(joints_in_target, base_in_tracker, g.length_offsets, 0.0)
    return dl_dq(equivalent, matrix_pose(M))


def calibrate_tracker(session: Session, options: CalibrationOptions | None = None) -> CalibrationResult:
    """Calibrate from tracker-frame measurements, estimating base_T_tracker and platform_T_target jointly.

    Args:
        session: samples whose ``poses`` are ``tracker_T_target`` (mm, rad).
        options: as for :func:`factors.solver.calibrate` (the 42-parameter model).

    Returns:
        A CalibrationResult in the gauge of the module docstring; ``registration`` holds X, Y and their
        6x6 covariances (rotation rad, translation mm, GTSAM's tangent order [rotation, translation]).
    """
    options = options or CalibrationOptions()
    if options.scale_factors:
        raise InputError("options.scale_factors", "the 48-parameter model is not available with frame 'tracker'")
    nominal = session.geometry
    if session.n_samples < MIN_SAMPLES:
        raise InputError("samples", f"{session.n_samples} samples: at least {MIN_SAMPLES} are needed")
    M = pose_matrix(session.poses)
    fk = forward_kinematics(nominal, session.leg_lengths)
    if not fk.converged.all():
        k = int(np.flatnonzero(~fk.converged)[0])
        raise InputError(f"samples[{k}].leg_lengths", "no pose of the nominal model reaches these leg lengths (mm)")
    X0, Y0 = hand_eye(pose_matrix(fk.poses), M)
    base = replace(session, poses=matrix_pose(X0 @ M @ np.linalg.inv(Y0)), frame="base")
    first = calibrate(base, options)  # starting parameters and outlier weights
    cal = CalibrationGraph(base, options.prior_sigma_mm)
    J_M = leg_jacobian_wrt_measurement(nominal, first.theta, X0, Y0, M)
    W0 = whitening_from_jacobians(J_M, session.noise)
    W = W0.copy()  # the factors read these in place; rows of rejected components are zeroed
    graph = gtsam.NonlinearFactorGraph()
    for n in range(session.n_samples):
        graph.add(
            tracker_factor(
                {
                    "T": cal.T,
                    "M": gtsam.Pose3(M[n]),
                    "p_nom": nominal.platform_joints,
                    "b_nom": nominal.base_joints,
                    "offsets0": nominal.length_offsets,
                    "legs": session.leg_lengths[n],
                    "W": W[n],
                }
            )
        )
    for n in range(cal.graph.size()):
        factor = cal.graph.at(n)
        if not isinstance(factor, gtsam.CustomFactor):  # the parameter priors
            graph.add(factor)
    C = gauge_matrix(nominal)
    graph.add(
        gtsam.CustomFactor(
            gtsam.noiseModel.Isotropic.Sigma(12, GAUGE_SIGMA_MM), list(LEG_KEYS), partial(_gauge_error, C, cal.T)
        )
    )
    result = cal.values_from_theta(first.theta)
    result.insert(KEY_X, gtsam.Pose3(X0))
    result.insert(KEY_Y, gtsam.Pose3(Y0))
    params = lm_params(options)

    def unweighted(values: gtsam.Values) -> np.ndarray:
        """(N, 6) whitened residuals with every component kept; the factors' weights are left as they were."""
        saved = W.copy()
        W[...] = W0
        e = np.array([graph.at(n).unwhitenedError(values) for n in range(session.n_samples)])
        W[...] = saved
        return e

    def kept(values: gtsam.Values) -> np.ndarray:
        return (np.abs(unweighted(values)) <= options.tukey_c).astype(float)

    # The outliers were found on tracker components mapped into the base frame; decide them again
    # on the tracker-frame components themselves, at the joint solution, until the kept set settles.
    weights = kept(result)
    iterations = 0
    for _ in range(5):
        W[...] = W0 * np.sqrt(weights)[:, :, None]
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, result, params)
        result = optimizer.optimize()
        iterations += optimizer.iterations()
        new_weights = kept(result)
        if np.array_equal(new_weights, weights):
            break
        weights = new_weights
    W[...] = W0 * np.sqrt(weights)[:, :, None]
    theta = cal.theta_from_values(result)
    warnings = list(first.warnings)
    converged = optimizer.iterations() < options.max_iterations
    if not converged:
        warnings.append(f"LM did not converge within {options.max_iterations} iterations")
    keys = gtsam.KeyVector([*LEG_KEYS, KEY_X, KEY_Y])
    try:
        joint = gtsam.Marginals(graph, result).jointMarginalCovariance(keys).fullMatrix()
        covariance = cal.covariance_of_theta(joint[:42, :42])
        cov_X, cov_Y = joint[42:48, 42:48], joint[48:54, 48:54]
    except RuntimeError as exc:
        warnings.append(f"covariance unavailable: GTSAM Marginals failed ({exc})")
        covariance = np.full((42, 42), np.nan)
        cov_X = cov_Y = np.full((6, 6), np.nan)
    X, Y = result.atPose3(KEY_X).matrix(), result.atPose3(KEY_Y).matrix()
    e = unweighted(result)
    kept_mask = weights > 0
    dof = int(kept_mask.sum()) - 42  # 42 + 12 unknowns, 12 fixed by the gauge
    registration: dict[str, Any] = {
        "frame": "tracker",
        "gauge": "base and platform frames fixed to the nominal joints (centroid and mean orientation)",
        "base_T_tracker": poses_rad_to_deg(matrix_pose(X)).tolist(),
        "platform_T_target": poses_rad_to_deg(matrix_pose(Y)).tolist(),
        "base_T_tracker_covariance": cov_X.tolist(),
        "platform_T_target_covariance": cov_Y.tolist(),
        "initial_base_T_tracker": poses_rad_to_deg(matrix_pose(X0)).tolist(),
    }
    out = replace(
        first,
        model=nominal.with_parameters(theta),
        theta=theta,
        covariance=covariance,
        whitened_residuals=e,
        weights=weights,
        converged=bool(converged and first.converged),
        iterations=first.iterations + iterations,
        final_error=float(optimizer.error()),
        variance_factor=float(np.sum(e[kept_mask] ** 2) / dof) if dof > 0 else float("nan"),
        warnings=warnings,
        covariance_method="gtsam.Marginals (joint with base_T_tracker, platform_T_target)",
        registration=registration,
    )
    return out
