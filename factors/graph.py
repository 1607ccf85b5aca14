"""The calibration factor graph of a Session: leg-length factors and priors.

Six variables, one per leg: ``theta_i = [dp_i (3), dl_i, db_i (3)]`` in mm
(SPEC section 1 order), relative to the session's nominal geometry. Priors
``theta ~ N(0, prior_sigma_mm^2 I)`` stand in for the paper's L2
regularisation: our cost is ``1/2 sum |e|^2 + |theta|^2 / (2 sigma_p^2)`` with
``e`` whitened by the pose sigma ``s``; multiplied by ``s^2`` it is the paper's
``1/2 sum r^2 + lambda/2 |theta|^2`` (its update ``(J'WJ + lambda I)^-1
(J'Wr + lambda dC)``) with ``lambda = s^2 / sigma_p^2``. The paper's
``lambda = 1e-5`` at ``s = 0.0167 mm`` is ``sigma_p = 5.3 mm``; our default
10 mm is weaker (``lambda = 2.8e-6``).

The GTSAM variables are ``phi_i = T_i^-1 theta_i`` with ``T_i = H_ii^-1/2``,
``H_ii`` the 7x7 block of leg i in the information (data plus priors) at the
nominal: block-Jacobi preconditioning, which leaves the estimate unchanged and
brings the condition number GTSAM's Cholesky sees from ~1e8 down to ~20.
"""

from __future__ import annotations

import gtsam
import numpy as np

from factors.leg_factor import LEG_KEYS, leg_length_factor
from kinematics.geometry import N_LEGS, PARAMS_PER_LEG, parameter_names
from kinematics.leg_noise import whitening_matrices
from kinematics.leg_residual import SampleArrays, leg_residual_and_jacobian, stacked_jacobian
from kinematics.session import Session


class CalibrationGraph:
    """A Session's factor graph plus the arrays behind its factors.

    Attributes:
        session: the measurements.
        arrays: per-sample constants.
        W: (N, 6, 6) whitening matrices.
        M: (N, 6, 6) ``diag(sqrt(w)) W``, the matrices the factors read.
        graph: the ``gtsam.NonlinearFactorGraph``.
    """

    def __init__(
        self,
        session: Session,
        prior_sigma_mm: float | None = 10.0,
        noise_model: gtsam.noiseModel.Base | None = None,
        scale_factors: bool = False,
        scale_prior_sigma: float = 1e-3,
    ):
        self.session = session
        # 7 parameters per leg, 8 with the leg-length scale error ds_i (48-parameter model)
        self.per_leg = PARAMS_PER_LEG + (1 if scale_factors else 0)
        self.n_params = N_LEGS * self.per_leg
        self.parameter_names = parameter_names(self.n_params)
        self.scale_prior_sigma = scale_prior_sigma
        self.arrays = SampleArrays.build(session.geometry, session.leg_lengths, session.poses)
        self.W = whitening_matrices(session.geometry, session.poses, session.noise)
        self.M = self.W.copy()
        self.prior_sigma_mm = prior_sigma_mm
        self.T = self._preconditioners()
        model = noise_model if noise_model is not None else gtsam.noiseModel.Unit.Create(N_LEGS)
        self.graph = gtsam.NonlinearFactorGraph()
        a = self.arrays
        for n in range(session.n_samples):
            self.graph.add(
                leg_length_factor(
                    self.T,
                    a.R[n],
                    a.offset_vectors[n],
                    a.length_offsets,
                    a.measured_lengths[n],
                    self.M[n],
                    model,
                    a.length_scales,
                )
            )
        if prior_sigma_mm is not None:
            leg_information = self.prior_information[: self.per_leg, : self.per_leg]
            for key, T_i in zip(LEG_KEYS, self.T, strict=True):
                # theta_i ~ N(0, D^-1) is phi_i ~ N(0, (T_i^T D T_i)^-1)
                prior = gtsam.noiseModel.Gaussian.Information(T_i.T @ leg_information @ T_i)
                self.graph.add(gtsam.PriorFactorVector(key, np.zeros(self.per_leg), prior))

    def _preconditioners(self) -> np.ndarray:
        """(6, k, k) ``T_i = H_ii^-1/2`` from the information at the nominal (k = 7 or 8)."""
        _, J = self.linearize(np.zeros(self.n_params))
        A = J.reshape(-1, self.n_params)
        k = self.per_leg
        T = np.empty((N_LEGS, k, k))
        for i in range(N_LEGS):
            block = slice(k * i, k * (i + 1))
            H_ii = A[:, block].T @ A[:, block] + self.prior_information[block, block]
            w, V = np.linalg.eigh(H_ii)
            # a leg the data do not constrain at all keeps a finite scale
            w = np.maximum(w, max(w[-1], 1.0) * 1e-12)
            T[i] = (V / np.sqrt(w)) @ V.T
        return T

    def values_from_theta(self, theta: np.ndarray) -> gtsam.Values:
        """GTSAM Values of the six leg variables for ``theta`` (42,), mm."""
        values = gtsam.Values()
        blocks = np.asarray(theta, dtype=float).reshape(N_LEGS, self.per_leg)
        for key, T_i, block in zip(LEG_KEYS, self.T, blocks, strict=True):
            values.insert(key, np.linalg.solve(T_i, block))
        return values

    def theta_from_values(self, values: gtsam.Values) -> np.ndarray:
        """(42,) parameters (mm) from GTSAM Values."""
        phi = np.stack([values.atVector(k) for k in LEG_KEYS])
        return np.einsum("ijk,ik->ij", self.T, phi).reshape(self.n_params)

    def covariance_of_theta(self, covariance_phi: np.ndarray) -> np.ndarray:
        """(n, n) covariance of theta (mm^2) from that of the variables."""
        T = np.zeros((self.n_params, self.n_params))
        k = self.per_leg
        for i in range(N_LEGS):
            block = slice(k * i, k * (i + 1))
            T[block, block] = self.T[i]
        return T @ covariance_phi @ T.T

    def set_weights(self, weights: np.ndarray) -> None:
        """Set per-component robust weights, (N, 6) in [0, 1], in every factor."""
        self.M[...] = np.sqrt(weights)[:, :, None] * self.W

    def linearize(self, theta: np.ndarray, want_jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Unweighted whitened residuals and Jacobian of all samples (vectorised).

        Args:
            theta: (n,) parameters (n = 42 or 48), mm.
            want_jacobian: also return the Jacobian.

        Returns:
            ((N, 6) whitened residuals ``W r``, (N, 6, n) ``d(W r)/dtheta`` or None).
        """
        r, G = self._raw(theta, want_jacobian)
        e = np.einsum("nij,nj->ni", self.W, r)
        if G is None:
            return e, None
        return e, self.W @ stacked_jacobian(G)

    def leg_residuals(self, theta: np.ndarray) -> np.ndarray:
        """(N, 6) leg-length residuals ``l - l_model`` at ``theta`` (n,), mm."""
        return self._raw(theta, False)[0]

    def _raw(self, theta: np.ndarray, want_jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        a = self.arrays
        blocks = theta.reshape(N_LEGS, self.per_leg)
        return leg_residual_and_jacobian(
            a.R, a.offset_vectors, a.length_offsets, a.measured_lengths, blocks, want_jacobian, a.length_scales
        )

    @property
    def prior_information(self) -> np.ndarray:
        """(n, n) diagonal information of the priors, 1/mm^2 (1 for ds); zero when priors are off."""
        if self.prior_sigma_mm is None:
            return np.zeros((self.n_params, self.n_params))
        sigma = np.full((N_LEGS, self.per_leg), self.prior_sigma_mm)
        if self.per_leg > PARAMS_PER_LEG:
            sigma[:, PARAMS_PER_LEG] = self.scale_prior_sigma
        return np.diag(1.0 / sigma.reshape(-1) ** 2)
