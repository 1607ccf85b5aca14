"""Graph builder for poses a tracker measures in its own frame (``"frame": "tracker"``).

A laser tracker or camera measures ``tracker_T_target`` (``M_n``) of a target on
the platform. With the unknowns ``base_T_tracker`` (X) and ``platform_T_target``
(Y), GTSAM ``Pose3`` variables, the platform pose is ``base_T_platform = X M_n
Y^-1`` and each sample's factor connects the six leg variables, X and Y.

Gauge: moving the base frame rigidly (base joints and X together) or the
platform frame (platform joints and Y together) leaves every leg length
unchanged: 12 directions no data can fix. Both frames are defined by the
nominal joints, ``sum_i db_i = 0``, ``sum_i b_i x db_i = 0``, ``sum_i dp_i = 0``,
``sum_i p_i x dp_i = 0`` (the joints' centroid and mean orientation stay the
nominal's), held by a linear factor of 1e-3 mm sigma.

Start: hand-eye calibration of X and Y from the nominal model's FK of the
commanded legs (:func:`kinematics.transforms.hand_eye`). The measurement noise
is whitened through ``d l / d M`` in the tracker's own components, evaluated at
the current estimate (:meth:`TrackerFrameProblem.update_whitening`).
"""

from __future__ import annotations

import gtsam
import numpy as np

from factors.problem.core import CalibrationProblem, Evaluation, State
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.jacobians import dl_dq
from kinematics.parameters import KINEMATIC_COLUMNS, N_LEGS, ParameterLayout
from kinematics.session import Session
from kinematics.transforms import hand_eye, invert, matrix_pose, pose_matrix, skew

KEY_BASE_T_TRACKER = gtsam.symbol("x", 0)
KEY_PLATFORM_T_TARGET = gtsam.symbol("y", 0)
GAUGE_DESCRIPTION = "base and platform frames fixed to the nominal joints (centroid and mean orientation)"


def gauge_matrix(nominal: Geometry, layout: ParameterLayout) -> np.ndarray:
    """(12, n_params) rows fixing the base and platform frames to the nominal joints (mm)."""
    k = layout.per_leg
    C = np.zeros((12, layout.n_params))
    rb = np.linalg.norm(nominal.base_joints, axis=1).mean()
    rp = np.linalg.norm(nominal.platform_joints, axis=1).mean()
    for i in range(N_LEGS):
        o = k * i
        C[0:3, o + 4 : o + 7] = np.eye(3)
        C[3:6, o + 4 : o + 7] = skew(nominal.base_joints[i]) / rb
        C[6:9, o : o + 3] = np.eye(3)
        C[9:12, o : o + 3] = skew(nominal.platform_joints[i]) / rp
    return C / N_LEGS


def tracker_measurement_jacobian(
    model: Geometry, base_T_tracker: np.ndarray, platform_T_target: np.ndarray, tracker_T_target: np.ndarray
) -> np.ndarray:
    """(N, 6, 6) d(model leg lengths)/d(measured pose [x, y, z, roll, pitch, yaw] in the tracker frame).

    The measured pose is the platform pose of an equivalent machine whose base is the tracker and
    whose platform joints are given in the target frame: its ``dl/dq`` is exactly this Jacobian.
    """
    tracker_T_base = invert(base_T_tracker)
    target_T_platform = invert(platform_T_target)
    equivalent = Geometry(
        model.platform_joints @ target_T_platform[:3, :3].T + target_T_platform[:3, 3],
        model.base_joints @ tracker_T_base[:3, :3].T + tracker_T_base[:3, 3],
        model.length_offsets,
        0.0,
        model.length_scales,
    )
    return dl_dq(equivalent, matrix_pose(tracker_T_target))


class TrackerFrameProblem(CalibrationProblem):
    """Leg-length residuals of tracker-frame samples; unknowns theta, base_T_tracker, platform_T_target.

    Combined sessions (:func:`kinematics.campaign.combine_sessions`) share the parameters and
    ``platform_T_target`` (the target stays on the platform) and each has its own
    ``base_T_tracker``: the poses are ordered ``(base_T_tracker of session 0, platform_T_target,
    base_T_tracker of session 1, ...)``; with ``shared_registration`` one ``base_T_tracker``
    serves them all (the tracker stayed in place).
    """

    frame = "tracker"

    def __init__(
        self,
        session: Session,
        layout: ParameterLayout,
        prior_sigmas: np.ndarray | None,
        shared_registration: bool = False,
        **kwargs,
    ):
        super().__init__(session, layout, prior_sigmas, **kwargs)
        self.tracker_T_target = pose_matrix(session.poses)
        self._initial: State | None = None
        self._gauge = gauge_matrix(self.nominal, layout)
        n = 1 if shared_registration else session.n_sessions
        self.sample_session = np.zeros(session.n_samples, int) if n == 1 else session.session_index
        self.pose_keys = (KEY_BASE_T_TRACKER, KEY_PLATFORM_T_TARGET, *(gtsam.symbol("x", k) for k in range(1, n)))
        self.pose_names = ("base_T_tracker", "platform_T_target", *(f"base_T_tracker[{k}]" for k in range(1, n)))

    def initial_state(self) -> State:
        """theta = 0 and the hand-eye registration (per session) from the nominal FK of the commanded legs.

        Raises:
            InputError: when the nominal reaches no pose for a sample's legs, or there are too few samples.
        """
        if self._initial is None:
            fk = forward_kinematics(self.nominal, self.session.leg_lengths)
            if not fk.converged.all():
                k = int(np.flatnonzero(~fk.converged)[0])
                raise InputError(
                    f"samples[{k}].leg_lengths", "no pose of the nominal model reaches these leg lengths (mm)"
                )
            self._commanded = fk.poses
            fits = []
            for k in range(len(self.pose_keys) - 1):
                rows = self.sample_session == k
                if rows.sum() < 3:
                    where = "samples" if len(self.pose_keys) == 2 else f"sessions[{k}].samples"
                    raise InputError(where, f"{int(rows.sum())} samples: the hand-eye start needs at least 3")
                fits.append(hand_eye(pose_matrix(fk.poses[rows]), self.tracker_T_target[rows]))
            X = [gtsam.Pose3(fit[0]) for fit in fits]
            self._initial = State(self.prior_mean.copy(), (X[0], gtsam.Pose3(fits[0][1]), *X[1:]))
            self.set_noise(self.session.noise, self._initial)
        return self._initial

    def commanded_poses(self, state: State) -> np.ndarray:
        """(N, 6) the nominal's FK of the commanded legs: the hand-eye start may be off by a degree, so the
        mapped measurements are no measure of where the legs were commanded."""
        self.initial_state()
        return self._commanded

    def frame_gauge_matrix(self) -> np.ndarray:
        """(12, n_params) the gauge rows (module docstring)."""
        return self._gauge

    def _frames(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """((N, 4, 4) each sample's base_T_tracker, (4, 4) platform_T_target)."""
        X = [state.poses[0].matrix(), *(p.matrix() for p in state.poses[2:])]
        return np.stack(X)[self.sample_session], state.poses[1].matrix()

    def base_frame_poses(self, state: State) -> np.ndarray:
        """(N, 6) ``X M_n Y^-1`` (mm, rad)."""
        X, Y = self._frames(state)
        return matrix_pose(X @ self.tracker_T_target @ invert(Y))

    def measurement_jacobian(self, state: State) -> np.ndarray:
        """(N, 6, 6) d(model legs)/d(tracker-frame measurement) at the state's model and registration."""
        X, Y = self._frames(state)
        model = self.nominal.with_parameters(self.layout.static_part(state.theta))
        J = np.empty((self.n_samples, N_LEGS, 6))
        for k in range(len(self.pose_keys) - 1):
            rows = self.sample_session == k
            J[rows] = tracker_measurement_jacobian(model, X[rows][0], Y, self.tracker_T_target[rows])
        return J

    def update_whitening(self, state: State) -> None:
        """Whiten (and take the pose-dependent features) at the current estimate: the hand-eye start may be off by a
        degree."""
        self.set_noise(self.noise, state)
        if self.layout.pose_dependent:
            self.set_feature_poses(self.base_frame_poses(state))

    def _evaluate(self, state: State, want_jacobian: bool = True) -> Evaluation:
        """Residuals (N, 6) mm; per-leg Jacobians (N, 6, k) and the (N, 6, 6 n_poses) Jacobian on the tangents."""
        Xm, Ym = self._frames(state)
        XM = Xm @ self.tracker_T_target  # (N, 4, 4) base_T_target
        base_T_platform = XM @ invert(Ym)
        R = base_T_platform[:, :3, :3]
        t = base_T_platform[:, :3, 3]
        nominal = self.nominal
        offsets = t[:, None, :] + np.einsum("njk,ik->nij", R, nominal.platform_joints) - nominal.base_joints
        blocks = self.layout.blocks(state.theta)
        r, G = self.residuals(R, offsets, state.theta, want_jacobian)
        if not want_jacobian:
            return Evaluation(r)
        scale = nominal.length_scales.copy()
        if self.layout.scale_factors:
            scale = scale * (1.0 + blocks[:, self.layout.column("ds")])
        if self.layout.thermal:  # d|L| enters the command times (1 - alpha dT)
            scale = scale / (1.0 - self.features[:, 2:3] * blocks[:, self.layout.column("ta")])
        platform = nominal.platform_joints + blocks[:, 0:3]  # joints in the platform frame
        joints = np.einsum("nij,kj->nki", R, platform) + t[:, None, :]  # ... in the base frame
        L = joints - (nominal.base_joints + blocks[:, 4 : len(KINEMATIC_COLUMNS)])
        u = L / np.linalg.norm(L, axis=-1, keepdims=True)
        R_X, t_X = Xm[:, :3, :3], Xm[:, :3, 3]
        in_tracker = np.einsum("nkc,ncd->nkd", joints - t_X[:, None, :], R_X)  # joints in the tracker frame
        in_target = (platform - Ym[:3, 3]) @ Ym[:3, :3]  # joints in the target frame
        u_X = np.einsum("nkc,ncd->nkd", u, R_X)
        u_Y = np.einsum("nic,ncd->nid", u, XM[:, :3, :3])
        # d r / d xi for xi = [rotation, translation] of X and of Y (GTSAM's Pose3 tangent)
        dX = np.concatenate([np.cross(u_X, in_tracker), -u_X], axis=-1) / np.broadcast_to(scale, r.shape)[..., None]
        dY = (
            np.concatenate([-np.cross(u_Y, in_target[None]), u_Y], axis=-1) / np.broadcast_to(scale, r.shape)[..., None]
        )
        P = np.zeros((self.n_samples, N_LEGS, 6 * len(self.pose_keys)))
        P[:, :, 6:12] = dY
        column = np.where(self.sample_session == 0, 0, 6 * (self.sample_session + 1))
        for c in np.unique(column):
            rows = column == c
            P[rows, :, c : c + 6] = dX[rows]
        return Evaluation(r, G, P)
