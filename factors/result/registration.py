"""Where a tracker stood: the registration of tracker-frame data (typed, with its document form).

``base_T_tracker`` maps tracker-frame coordinates into the base frame and
``platform_T_target`` target-frame coordinates into the platform frame (4x4,
mm); their covariances are 6x6 in GTSAM's tangent order [rotation (rad),
translation (mm)]. In documents the poses are [x, y, z, roll, pitch, yaw] in mm
and deg (docs/formats.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from factors.result.reader import ReadsBlock
from factors.result.schema import RegistrationPublic
from factors.solve.gauss_newton import Termination
from factors.thresholds import REGISTRATION_TOL
from kinematics.errors import InputError
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg
from kinematics.transforms import invert, matrix_pose, pose_matrix


def read_matrix(doc: Any, key: str, where: str, n: int) -> np.ndarray:
    """An n x n matrix at ``doc[key]`` (JSON nulls read as NaN); InputError naming ``where.key``."""
    try:
        rows = doc[key]
        value = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}.{key}", f"expected a {n} x {n} matrix") from None
    if value.shape != (n, n):
        raise InputError(f"{where}.{key}", f"expected a {n} x {n} matrix, got {list(value.shape)}")
    return value


def _pose_doc(T: np.ndarray) -> list[float]:
    return poses_rad_to_deg(matrix_pose(T)).tolist()


def _pose_from_doc(value: Any, where: str) -> np.ndarray:
    try:
        q = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(where, "expected [x, y, z, roll, pitch, yaw] in mm and deg") from None
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise InputError(where, "expected 6 finite numbers [x, y, z, roll, pitch, yaw] in mm and deg")
    return pose_matrix(poses_deg_to_rad(q))


@dataclass(frozen=True, kw_only=True)
class Registration(ReadsBlock):
    """Where a tracker stood: the registration of a tracker-frame calibration (or re-registration).

    Attributes:
        base_T_tracker: (4, 4) the tracker frame in the base frame (mm).
        platform_T_target: (4, 4) the target frame in the platform frame (mm).
        base_T_tracker_covariance, platform_T_target_covariance: (6, 6) in GTSAM's tangent
            order [rotation (rad), translation (mm)].
        gauge: how the base and platform frames are defined.
        initial_base_T_tracker: (4, 4) the hand-eye start, or None.
    """

    schema: ClassVar[type] = RegistrationPublic  # the block's one definition
    where: ClassVar[str] = "registration"

    base_T_tracker: np.ndarray
    platform_T_target: np.ndarray
    base_T_tracker_covariance: np.ndarray
    platform_T_target_covariance: np.ndarray
    gauge: str
    initial_base_T_tracker: np.ndarray | None = None

    def base_T_platform(self, tracker_T_target: np.ndarray) -> np.ndarray:
        """(N, 4, 4) platform poses in the base frame of (N, 4, 4) tracker measurements: ``X M Y^-1``."""
        return self.base_T_tracker @ tracker_T_target @ invert(self.platform_T_target)

    def to_dict(self) -> dict[str, Any]:
        """The ``registration`` block (poses as [x, y, z, roll, pitch, yaw] in mm and deg)."""
        doc: dict[str, Any] = {
            "frame": "tracker",
            "gauge": self.gauge,
            "base_T_tracker": _pose_doc(self.base_T_tracker),
            "platform_T_target": _pose_doc(self.platform_T_target),
            "base_T_tracker_covariance": self.base_T_tracker_covariance.tolist(),
            "platform_T_target_covariance": self.platform_T_target_covariance.tolist(),
        }
        if self.initial_base_T_tracker is not None:
            doc["initial_base_T_tracker"] = _pose_doc(self.initial_base_T_tracker)
        return doc

    @classmethod
    def from_block(cls, block: RegistrationPublic, where: str) -> Registration:
        """The block of a validated ``registration`` block (:class:`RegistrationPublic`)."""
        initial = block.initial_base_T_tracker
        covariances = block.model_dump(include={"base_T_tracker_covariance", "platform_T_target_covariance"})
        return cls(
            base_T_tracker=_pose_from_doc(block.base_T_tracker, f"{where}.base_T_tracker"),
            platform_T_target=_pose_from_doc(block.platform_T_target, f"{where}.platform_T_target"),
            base_T_tracker_covariance=read_matrix(covariances, "base_T_tracker_covariance", where, 6),
            platform_T_target_covariance=read_matrix(covariances, "platform_T_target_covariance", where, 6),
            gauge=block.gauge,
            initial_base_T_tracker=None
            if initial is None
            else _pose_from_doc(initial, f"{where}.initial_base_T_tracker"),
        )


@dataclass(frozen=True, kw_only=True)
class Reregistration:
    """A tracker placed anew: its registration for a new session, with the model fixed.

    Attributes:
        registration: the new ``base_T_tracker`` (and ``platform_T_target``); covariances include the
            model's own uncertainty pushed through (NaN, stored as null, when the model has none).
        leg_rms_before_mm: RMS leg residual of the session with the result's old registration (nan if none).
        leg_rms_after_mm: ... with the new one (kept components).
        rejected_components: pose components rejected as outliers.
        estimated_target: whether ``platform_T_target`` was estimated too.
        termination: how the final solve stopped (:class:`factors.solve.gauss_newton.Termination`).
        warnings: non-convergence of any of its solves, an unavailable covariance.
    """

    registration: Registration
    leg_rms_before_mm: float
    leg_rms_after_mm: float
    rejected_components: int
    estimated_target: bool
    termination: Termination | None = None
    warnings: tuple[str, ...] = ()

    @property
    def converged(self) -> bool:
        """The final solve stopped by its tolerance."""
        return self.termination is None or self.termination.converged

    def to_dict(self) -> dict[str, Any]:
        """The re-registration document (mm, deg)."""
        return {
            "registration": self.registration.to_dict(),
            "leg_rms_before_mm": self.leg_rms_before_mm,
            "leg_rms_after_mm": self.leg_rms_after_mm,
            "rejected_components": self.rejected_components,
            "estimated_target": self.estimated_target,
            "converged": self.converged,
            "termination": None if self.termination is None else self.termination.to_dict(),
            "warnings": list(self.warnings),
        }

    def note(self, n_samples: int) -> str:
        """One sentence for the result's warnings: where the tracker was re-registered and how well."""
        return (
            f"re-registered on a tracker-frame session of {n_samples} samples: leg RMS "
            f"{self.leg_rms_before_mm:.3g} mm with the old registration, {self.leg_rms_after_mm:.3g} mm with the "
            "new one"
        )


MIN_REREGISTRATION_SAMPLES = 6


def reregister(result, session, estimate_target: bool = False) -> Reregistration:
    """Estimate where the tracker stood for a new tracker-frame ``session``, the model of ``result`` fixed.

    Robust Gauss-Newton (:func:`factors.solve.gauss_newton.solve`) on the pose tangents only, with the
    calibration's own robust options (method, ``huber_k``, ``tukey_c``, ``estimate_noise``,
    ``irls_max_iterations``): Huber, then (robust) Tukey with the noise rescaled by its MAD, then the
    kept set polished until it settles; ``base_T_tracker``, and ``platform_T_target`` when
    ``estimate_target`` (else the result's). The covariance is the data's plus the model's (its
    covariance pushed through the registration's dependence on the parameters).

    Raises:
        InputError: not a tracker-frame session, fewer than 6 poses, legs the model cannot reach.
    """
    from factors.problem.tracker_frame import GAUGE_DESCRIPTION

    options = result.options
    problem, state = _start(result, session, estimate_target)
    old = result.registration
    before = float("nan") if old is None else _rms(problem, result.theta, old.base_T_tracker, old.platform_T_target)
    free = np.zeros(problem.n_unknowns, bool)
    free[state.theta.size : state.theta.size + (12 if estimate_target else 6)] = True
    stages = _stages(problem, state, options, free)
    final = stages[-1]
    state, weights = final.state, final.weights if options.method == "robust" else np.ones((session.n_samples, 6))
    warnings = [f"re-registration: {t.termination.message}" for t in stages if not t.termination.converged]
    cov = _pose_covariance(problem, state, weights, free, result.covariance)
    p = 12 if estimate_target else 6
    if not np.all(np.isfinite(cov[:p, :p])):
        warnings.append("re-registration: covariance unavailable (the model's covariance or the data's is singular)")
    r = problem.evaluate(state, False).r
    X, Y = (p.matrix() for p in state.poses)
    kept_Y = old.platform_T_target_covariance if old else np.full((6, 6), np.nan)
    cov_Y = cov[6:12, 6:12] if estimate_target else kept_Y
    registration = Registration(
        base_T_tracker=X,
        platform_T_target=Y,
        base_T_tracker_covariance=cov[:6, :6],
        platform_T_target_covariance=cov_Y,
        gauge=GAUGE_DESCRIPTION,
        initial_base_T_tracker=state.poses[0].matrix(),
    )
    after = float(np.sqrt(np.mean(r[weights > 0] ** 2)))
    rejected = int((weights == 0).sum())
    return Reregistration(
        registration=registration,
        leg_rms_before_mm=before,
        leg_rms_after_mm=after,
        rejected_components=rejected,
        estimated_target=estimate_target,
        termination=final.termination,
        warnings=tuple(warnings),
    )


def _stages(problem, state, options, free: np.ndarray) -> list:
    """The robust solve of the registration poses alone (``free``: the unknowns that move), as the options'
    method does it: each stage's :class:`factors.solve.gauss_newton.KernelResult`, the last one the answer."""
    from factors.solve.gauss_newton import Loss, solve
    from factors.solve.noise import mad_start

    kw = {
        "free": free,
        "tol": REGISTRATION_TOL,
        "max_linearizations": 50,
        "max_reweightings": options.irls_max_iterations,
    }
    if options.method == "least-squares":
        return [solve(problem, state, Loss("fixed", weights=np.ones((problem.n_samples, 6))), **kw)]
    kind = "huber-norm" if options.method == "huber" else "huber"
    stages = [solve(problem, state, Loss(kind, options.effective_huber_k), **kw)]
    if options.method == "robust":
        if options.estimate_noise:
            problem.set_noise(mad_start(problem, stages[-1].state, problem.session.noise), stages[-1].state)
        stages.append(solve(problem, stages[-1].state, Loss("tukey", options.tukey_c), **kw))
        stages.append(solve(problem, stages[-1].state, Loss("fixed"), kept_set_c=options.tukey_c, **kw))
    return stages


def _start(result, session, estimate_target: bool):
    """The tracker-frame problem with the model's parameters, and the hand-eye start from the model's FK."""
    from dataclasses import replace

    import gtsam

    from factors.problem.core import State
    from factors.problem.tracker_frame import TrackerFrameProblem
    from kinematics.forward import forward_kinematics
    from kinematics.transforms import hand_eye

    if session.frame != "tracker":
        raise InputError("frame", 're-registration needs a tracker-frame session ("frame": "tracker")')
    if session.n_samples < MIN_REREGISTRATION_SAMPLES:
        raise InputError(
            "samples",
            f"{session.n_samples} samples: re-registering the tracker needs at least "
            f"{MIN_REREGISTRATION_SAMPLES} poses",
        )
    reference = None if result.conditions is None else result.conditions.reference
    if result.layout.terms and session.conditions is None:  # taken at the model's reference conditions
        session = replace(session, conditions=np.tile(reference, (session.n_samples, 1)))
    problem = TrackerFrameProblem(
        replace(session, geometry=result.nominal),
        result.layout,
        None,
        reference=reference if result.layout.terms else None,
    )
    fk = forward_kinematics(result.model, session.leg_lengths)
    if not fk.converged.all():
        k = int(np.flatnonzero(~fk.converged)[0])
        raise InputError(f"samples[{k}].leg_lengths", "no pose of the calibrated model reaches these leg lengths (mm)")
    M = problem.tracker_T_target
    X0, Y0 = hand_eye(pose_matrix(fk.poses), M)
    if not estimate_target and result.registration is not None:
        Y0 = result.registration.platform_T_target
        X0 = _mean_transform(pose_matrix(fk.poses) @ Y0 @ invert(M))
    state = State(result.theta, (gtsam.Pose3(X0), gtsam.Pose3(Y0)))
    problem.set_noise(session.noise, state)
    return problem, state


def _rms(problem, theta: np.ndarray, base_T_tracker: np.ndarray, platform_T_target: np.ndarray) -> float:
    """RMS leg residual (mm) of the problem's samples with a given registration."""
    import gtsam

    from factors.problem.core import State

    state = State(theta, (gtsam.Pose3(base_T_tracker), gtsam.Pose3(platform_T_target)))
    return float(np.sqrt(np.mean(problem.evaluate(state, False).r ** 2)))


def _mean_transform(T: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_matrix(T[:, :3, :3]).mean().as_matrix()
    out[:3, 3] = T[:, :3, 3].mean(axis=0)
    return out


def _pose_covariance(problem, state, weights, free: np.ndarray, theta_covariance: np.ndarray) -> np.ndarray:
    """(12, 12) covariance of the tangents: the data's, plus the model's covariance pushed through.

    NaN where it is unavailable (a singular data information, or a model without a finite covariance):
    never zeros, which would read as an exact frame.
    """
    from factors.problem.normal_equations import normal_equations

    ev = problem.evaluate(state, want_jacobian=True)
    sw = np.sqrt(weights)
    n = state.theta.size
    cols = free[n:]
    P = ev.P[:, :, cols]
    H, _ = normal_equations(sw[:, :, None] * problem.W, ev.G, P, sw * problem.whiten(ev.r))
    out = np.full((12, 12), np.nan)
    H_pp, H_pt = H[n:, n:], H[n:, :n]
    try:
        data = np.linalg.inv(H_pp)
    except np.linalg.LinAlgError:
        return out
    sensitivity = -data @ H_pt  # d tangent / d theta at the optimum
    model = sensitivity @ theta_covariance @ sensitivity.T  # NaN when the model has no covariance
    p = int(cols.sum())
    out[:p, :p] = data + model
    return out
