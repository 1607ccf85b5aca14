"""The calibration problem: what a graph builder hands to the estimation stages.

A problem holds one session's measurements, the parameter layout
(:mod:`kinematics.parameters`), the noise and its whitening, the priors (and a
gauge, where the frames need one), and evaluates the raw leg residuals
``r = l - l_model`` (N, 6; mm) and their Jacobians at a :class:`State`,
vectorised over the samples. Two builders exist: :mod:`factors.problem.base_frame`
(poses measured in the base frame) and :mod:`factors.problem.tracker_frame` (poses of a
target measured by a tracker in its own frame, with ``base_T_tracker`` and
``platform_T_target`` as extra unknowns). Every stage of
:func:`factors.solve.pipeline.calibrate` works on this interface only.

Unknowns are ordered ``[theta (n_params), tangent of each registration pose (6 each)]``;
pose tangents follow GTSAM's ``Pose3`` convention ``[rotation (rad), translation (mm)]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.problem.normal_equations import normal_equations
from factors.thresholds import GAUGE_SIGMA_MM, MIN_REDUNDANCY, RANK_TOL, WEIGHT_FLOOR
from kinematics.backlash import approach_signs
from kinematics.campaign import session_slices
from kinematics.conditions import condition_features
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.leg_noise import invert_jacobians, whitening_from_jacobians
from kinematics.leg_residual import leg_residual_and_jacobian
from kinematics.leg_terms import leg_basis
from kinematics.parameters import N_LEGS, ParameterLayout
from kinematics.session import Noise, Session

# priors that are not tolerances: the expansion coefficients' (physics) and the stroke spline's (chosen by the data)
PHYSICS_PRIOR_GROUPS = ("thermal_per_k", "thermal_plates_per_k", "stroke_bend_mm", "stroke_smoothness_mm")
SHARED_UNIT = 1e-6  # 1/K: the shared expansion coefficients' ties are written per ppm/K
PAYLOAD_TIE_UNIT = 1e-3  # mm: the payload's ties are written per micrometre


@dataclass(frozen=True)
class State:
    """A point of the unknowns.

    Attributes:
        theta: (n_params,) parameters (mm; ``ds`` dimensionless).
        poses: registration poses as ``gtsam.Pose3`` (tracker frame: base_T_tracker, platform_T_target).
    """

    theta: np.ndarray
    poses: tuple[gtsam.Pose3, ...] = ()

    def retract(self, delta: np.ndarray) -> State:
        """The state moved by ``delta`` (n_unknowns,): theta added, each pose retracted by its tangent."""
        n = self.theta.size
        poses = tuple(p.retract(delta[n + 6 * j : n + 6 * j + 6]) for j, p in enumerate(self.poses))
        return State(self.theta + delta[:n], poses)

    def prior_vector(self) -> np.ndarray:
        """(n_unknowns,) the point the priors' gradient is taken at: theta, zero tangents."""
        return np.concatenate([self.theta, np.zeros(6 * len(self.poses))])


@dataclass(frozen=True)
class Evaluation:
    """Raw residuals and Jacobians at one state.

    Attributes:
        r: (N, 6) leg residuals ``l - l_model``, mm.
        G: (N, 6, k) ``d r_i / d theta_i`` per leg, or None.
        P: (N, 6, p) ``d r / d tangents`` of the registration poses, or None (none, or not asked).
    """

    r: np.ndarray
    G: np.ndarray | None = None
    P: np.ndarray | None = None


class CalibrationProblem:
    """Base class of the graph builders (see the module docstring).

    Attributes:
        session: the measurements (poses as measured, in ``frame``).
        layout: which parameters each leg carries.
        noise: the 1-sigma noise currently used for whitening (declared, or estimated).
        W: (N, 6, 6) whitening matrices of the leg residuals for ``noise``.
        prior_sigmas: (n_params,) 1-sigma of the priors, or None (priors off).
        prior_mean: (n_params,) their means (zero but for the thermal expansion coefficients).
        reference: (2,) reference conditions [deg, C] of the condition terms, or None.
        features: (N, 3) condition features of the samples (:func:`kinematics.conditions.condition_features`),
            (N, 3 + 36) with a pose-dependent term (``gravity-statics``, ``thermal-plates``; at the measured
            poses in the base frame), or None without condition terms.
        pose_keys: GTSAM keys of the registration poses (empty in the base frame).
        pose_names: their frame-explicit names.
        n_gauge: directions held by gauge rows: those no data fix (12 in the tracker frame) and the ties of the
            shared columns.
    """

    frame = "base"
    pose_keys: tuple[int, ...] = ()
    pose_names: tuple[str, ...] = ()

    def __init__(
        self,
        session: Session,
        layout: ParameterLayout,
        prior_sigmas: np.ndarray | None,
        prior_mean: np.ndarray | None = None,
        reference: np.ndarray | None = None,
    ):
        self.session = session
        self.nominal = session.geometry
        self.layout = layout
        self.prior_sigmas = None if prior_sigmas is None else np.asarray(prior_sigmas, dtype=float)
        self.prior_mean = np.zeros(layout.n_params) if prior_mean is None else np.asarray(prior_mean, dtype=float)
        self.noise = session.noise
        self.W = np.empty((session.n_samples, N_LEGS, N_LEGS))
        self.reference = reference
        self.features = None
        # the leg terms' columns of the commands; the backlash term's approach directions: each session's samples
        # in the order they were commanded
        approach = approach_signs(session.leg_lengths, session_slices(session)) if layout.backlash else None
        self.leg_basis = leg_basis(layout, session.leg_lengths, approach)
        if layout.terms:
            if session.conditions is None or reference is None:
                raise InputError("options.terms", "condition terms need sessions with conditions")
            # the statics' forces at the measured base-frame poses (tracker frame: at the nominal forward
            # kinematics of the commands until the registration is known, see :meth:`set_feature_poses`)
            poses = None
            if layout.pose_dependent:
                poses = (
                    session.poses
                    if self.frame == "base"
                    else forward_kinematics(self.nominal, session.leg_lengths).poses
                )
            self.set_feature_poses(poses)

    def set_feature_poses(self, poses: np.ndarray | None) -> None:
        """Take the pose-dependent terms' features (the statics' forces, the rings' leg directions) at base-frame
        poses (N, 6; mm, rad): constants of the solve (they change by ~0.1 % per mm of pose, far below what moves
        the estimate)."""
        self.features = condition_features(self.session.conditions, self.reference, self.nominal, poses)
        self._last = None

    def residuals(self, R: np.ndarray, offsets: np.ndarray, theta: np.ndarray, want_jacobian: bool):
        """:func:`kinematics.leg_residual.leg_residual_and_jacobian` of the samples with this problem's layout."""
        nominal = self.nominal
        return leg_residual_and_jacobian(
            R,
            offsets,
            nominal.length_offsets,
            self.session.leg_lengths,
            self.layout.blocks(theta),
            want_jacobian,
            nominal.length_scales,
            self.layout,
            self.features,
            self.leg_basis,
        )

    # --- sizes --------------------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return self.session.n_samples

    @property
    def n_params(self) -> int:
        """Number of calibrated parameters (42, 48, ...)."""
        return self.layout.n_params

    @property
    def n_unknowns(self) -> int:
        """Parameters plus 6 per registration pose."""
        return self.n_params + 6 * len(self.pose_keys)

    @property
    def min_samples(self) -> int:
        """Fewest samples whose 6 leg equations each can determine the unknowns the gauge leaves free."""
        return -(-(self.n_unknowns - self.n_gauge) // N_LEGS)

    @property
    def required_samples(self) -> int:
        """Fewest samples a calibration is worth running on: the free unknowns plus ``MIN_REDUNDANCY``
        redundant components (below it outliers cannot be found nor the noise learned), 6 per sample."""
        return -(-(self.n_unknowns - self.n_gauge + int(np.ceil(MIN_REDUNDANCY))) // N_LEGS)

    # --- to be provided by a builder ----------------------------------------------------
    def initial_state(self) -> State:
        """Where the estimation starts (the nominal, and a registration guess)."""
        return State(self.prior_mean.copy())

    def state_from(self, layout: ParameterLayout, state: State) -> State:
        """``state`` of a problem over the same session with parameter ``layout`` (a nested model: a subset of
        the condition terms) as a state of this problem: shared parameters by name, the others at this problem's
        prior mean; the registration poses as they are."""
        theirs = dict(zip(layout.names, state.theta, strict=True))
        theta = [theirs.get(name, prior) for name, prior in zip(self.layout.names, self.prior_mean, strict=True)]
        return State(np.array(theta, dtype=float), state.poses)

    def evaluate(self, state: State, want_jacobian: bool = True) -> Evaluation:
        """Raw residuals (and Jacobians) of all samples at ``state``.

        The last evaluation is kept: the stages often ask again for the state they just
        reached (its residuals after a solve, its Jacobian for the next one).
        """
        last = getattr(self, "_last", None)
        if last is not None and last[0] is state and (last[1].G is not None or not want_jacobian):
            return last[1]
        ev = self._evaluate(state, want_jacobian)
        self._last = (state, ev)
        return ev

    def _evaluate(self, state: State, want_jacobian: bool = True) -> Evaluation:
        """The builder's evaluation (see :meth:`evaluate`)."""
        raise NotImplementedError

    def measurement_jacobian(self, state: State) -> np.ndarray:
        """(N, 6, 6) d(model leg lengths)/d(measured pose components) used for the whitening."""
        raise NotImplementedError

    def base_frame_poses(self, state: State) -> np.ndarray:
        """(N, 6) the measured poses mapped into the base frame (mm, rad) at ``state``."""
        return self.session.poses

    def commanded_poses(self, state: State) -> np.ndarray:
        """(N, 6) the poses the samples' legs were commanded to (mm, rad), checked against the declared workspace."""
        return self.base_frame_poses(state)

    def update_whitening(self, state: State) -> None:
        """Re-evaluate the whitening at ``state`` where it depends on the estimate (no-op by default)."""

    def frame_gauge_matrix(self) -> np.ndarray | None:
        """(n_frame_gauge, n_params) rows the builder's gauge holds at zero (its frames' definition), or None."""
        return None

    def tie_matrices(self) -> list[tuple[np.ndarray, float]]:
        """The model's ties, each ((r, n_params) rows held at zero, their unit): the shared columns' equality
        across the legs (:meth:`kinematics.parameters.ParameterLayout.shared_constraints`, per
        :data:`SHARED_UNIT`) and, with a declared payload, the statics' moment columns at its centre of mass
        (:meth:`kinematics.parameters.ParameterLayout.payload_constraints`, per :data:`PAYLOAD_TIE_UNIT`)."""
        ties = (
            (self.layout.shared_constraints(), SHARED_UNIT),
            (self.layout.payload_constraints(self.nominal.payload), PAYLOAD_TIE_UNIT),
        )
        return [(rows, unit) for rows, unit in ties if rows is not None]

    def gauge_matrix(self) -> np.ndarray | None:
        """(n_gauge, n_params) rows held at zero, or None: the frames' gauge, then the ties (:meth:`tie_matrices`,
        each row over its unit, so that ``gauge_sigma`` holds them to 1e-9 /K and 1e-6 mm)."""
        rows = [self.frame_gauge_matrix(), *(rows / unit for rows, unit in self.tie_matrices())]
        rows = [r for r in rows if r is not None]
        return np.vstack(rows) if rows else None

    def term_dof(self, term: str) -> int:
        """Free parameters of one term: :meth:`kinematics.parameters.ParameterLayout.term_dof`, less the
        payload's ties for ``gravity-statics``."""
        ties = self.layout.payload_constraints(self.nominal.payload) if term == "gravity-statics" else None
        return self.layout.term_dof(term) - (0 if ties is None else ties.shape[0])

    @property
    def n_gauge(self) -> int:
        """Directions no data fix (the frames' gauge) or the model ties (shared columns), held by the gauge rows."""
        C = self.gauge_matrix()
        return 0 if C is None else C.shape[0]

    # --- shared -------------------------------------------------------------------------
    def set_noise(self, noise: Noise, state: State) -> None:
        """Whiten with ``noise`` (sigmas at ``state``'s measurement Jacobian)."""
        J = self.measurement_jacobian(state)
        if getattr(self, "measurement_J", None) is not J:  # a new Jacobian: invert it once
            self.measurement_J, self._J_inv = J, invert_jacobians(J)
        self.noise = noise
        self.W = whitening_from_jacobians(J, noise, self._J_inv)

    def whiten(self, r: np.ndarray) -> np.ndarray:
        """(N, 6) whitened residuals ``W r`` of raw residuals r (N, 6)."""
        return (self.W @ r[:, :, None])[:, :, 0]

    def whitened(self, state: State) -> np.ndarray:
        """(N, 6) unweighted whitened residuals at ``state`` (unit variance on clean data)."""
        return self.whiten(self.evaluate(state, want_jacobian=False).r)

    @property
    def parameter_prior_information(self) -> np.ndarray:
        """(n_params, n_params) diagonal information of the priors (zero where priors are off)."""
        if self.prior_sigmas is None:
            return np.zeros((self.n_params, self.n_params))
        return np.diag(1.0 / self.prior_sigmas**2)  # zero where a group has no prior (inf)

    @property
    def gauge_sigma(self) -> float:
        """1-sigma (mm) with which the gauge rows are held at zero (:data:`GAUGE_SIGMA_MM`)."""
        return GAUGE_SIGMA_MM

    @property
    def tolerance_priors_off(self) -> bool:
        """No prior on the kinematic (and scale, gravity) parameters: only the data may identify them.

        The thermal prior does not count: its mean is physics (steel), not a tolerance.
        """
        if self.prior_sigmas is None:
            return True
        tolerance = np.array([g not in PHYSICS_PRIOR_GROUPS for g in self.layout.groups])
        return bool(np.all(np.isinf(self.prior_sigmas[tolerance])))

    @property
    def prior_offset(self) -> np.ndarray:
        """(n_unknowns,) the priors' means: the gradient of the priors is ``P (x - prior_offset)``."""
        return np.concatenate([self.prior_mean, np.zeros(6 * len(self.pose_keys))])

    @property
    def prior_information(self) -> np.ndarray:
        """(n_unknowns, n_unknowns) information of the priors and the gauge (no data)."""
        P = np.zeros((self.n_unknowns, self.n_unknowns))
        P[: self.n_params, : self.n_params] = self.parameter_prior_information
        C = self.gauge_matrix()
        if C is not None:
            P[: self.n_params, : self.n_params] += C.T @ C / self.gauge_sigma**2
        return P

    def information(self, state: State, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, Evaluation]:
        """Gauss-Newton ``H`` and gradient ``g`` (data, priors, gauge) at ``state`` with component weights.

        Args:
            state: where to linearise.
            weights: (N, 6) per-component weights in [0, 1].

        Returns:
            ((n_u, n_u) H, (n_u,) g, the Evaluation), so that ``-H^-1 g`` is the Gauss-Newton step.
        """
        ev = self.evaluate(state, want_jacobian=True)
        sw = np.sqrt(weights)
        M = sw[:, :, None] * self.W
        H, g = normal_equations(M, ev.G, ev.P, sw * self.whiten(ev.r))
        P = self.prior_information
        return H + P, g + P @ (state.prior_vector() - self.prior_offset), ev

    def preconditioner(self, state: State, weights: np.ndarray) -> np.ndarray:
        """(n_params, m) ``T = N (N^T H N)^-1/2``: ``N`` (n_params, m) an orthonormal basis of the directions the
        gauge and tie rows leave free (:meth:`gauge_matrix`; all of them when there are none), ``H`` the
        parameters' information (data at ``state`` with component ``weights`` (N, 6), and priors).

        GTSAM's variable is ``phi`` with ``theta = theta_0 + T phi``: the gauge and the ties hold exactly
        (the kernel holds them by stiff rows at ``gauge_sigma``, whose information, ~1e24 for the thermal
        ties, would leave LM's Cholesky no digits for the rest), and in ``phi`` the parameters'
        information is the identity, so that one damping treats every direction alike (the paper's
        geometry, all joints at z = 0, has a condition number of ~1e8 in theta). Directions the
        information does not constrain keep a finite scale (eigenvalues floored at ``WEIGHT_FLOOR`` of
        the largest).
        """
        ev = self.evaluate(state, want_jacobian=True)
        sw = np.sqrt(weights)
        H, _ = normal_equations(sw[:, :, None] * self.W, ev.G, None, sw * self.whiten(ev.r))
        N = self.free_directions()
        w, V = np.linalg.eigh(N.T @ (H + self.parameter_prior_information) @ N)
        w = np.maximum(w, max(w[-1], 1.0) * WEIGHT_FLOOR)
        return N @ ((V / np.sqrt(w)) @ V.T)

    def free_directions(self) -> np.ndarray:
        """(n_params, n_params - n_gauge) orthonormal basis of the null space of the gauge and tie rows."""
        C = self.gauge_matrix()
        if C is None:
            return np.eye(self.n_params)
        C = C / np.linalg.norm(C, axis=1, keepdims=True)  # the rows' units (1e-9 /K ...) do not decide the rank
        _, s, Vt = np.linalg.svd(C)
        rank = int(np.sum(s > s[0] * RANK_TOL))
        return Vt[rank:].T
