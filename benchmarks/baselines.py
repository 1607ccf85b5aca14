"""Baselines for the benchmarks, outside the product path.

* :func:`paper_lm`: the paper's calibration (Kazezkhan et al. 2025, section 3).
  Pose residuals ``r = q_measured - FK(model, l)`` in mm and deg (the paper
  does not say; with radians the angle rows carry no weight next to the mm
  rows and the orientation error stays near the nominal's, far from the
  paper's own figures, while degrees balance the rows as its tables imply), the
  linearised error model ``J_B = J_q^-1 J_c`` (eq. 25; here the exact
  ``dFK/dtheta`` at the current model), and the update of eq. 29,
  ``dC <- dC - (J'WJ + mu I + lambda I)^-1 (J'Wr + lambda dC)``, with Huber
  weights (eq. 28) at ``delta = 1.5 sigma`` per component and
  ``lambda = 1e-5``. ``robust=False`` is the paper's "traditional LM"
  (W = I, lambda = 0). ``mu`` starts at ``1e-3 max diag(J'WJ)`` and is
  divided by 10 on a successful step, multiplied by 10 otherwise.
* :func:`scipy_huber`: ``scipy.optimize.least_squares(loss="huber")`` on the
  same pose residuals divided by their sigmas, with the analytic Jacobian: the
  script a user would otherwise write.

Both return a :class:`BaselineResult` with the estimate and convergence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from kinematics.bound import pose_sensitivity
from kinematics.forward import forward_kinematics
from kinematics.geometry import N_PARAMS, Geometry
from kinematics.session import Session


@dataclass(frozen=True)
class BaselineResult:
    """Estimate of a baseline: (42,) theta (mm), the model, convergence."""

    theta: np.ndarray
    model: Geometry
    converged: bool
    iterations: int
    message: str = ""


def pose_residuals(session: Session, theta: np.ndarray, angle_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Pose residuals of all samples and their Jacobian (mm and rad times ``angle_scale``).

    Returns:
        ((N, 6) ``q_measured - FK(nominal + theta, l)``, (N, 6, 42) d/dtheta);
        rows of samples whose FK fails are NaN.
    """
    model = session.geometry.with_parameters(theta)
    fk = forward_kinematics(model, session.leg_lengths, initial=session.poses)
    r = session.poses - fk.poses
    # dFK/dtheta = -J_q^-1 dl/dtheta, so dr/dtheta = +J_q^-1 dl/dtheta
    safe = np.where(fk.converged[:, None], fk.poses, session.poses)
    J = -pose_sensitivity(model, safe)
    scale = np.array([1.0, 1.0, 1.0, angle_scale, angle_scale, angle_scale])
    return r * scale, J * scale[None, :, None]


def paper_lm(
    session: Session,
    robust: bool = True,
    delta_sigmas: float = 1.5,
    lam: float = 1e-5,
    max_iterations: int = 100,
    tol: float = 1e-10,
) -> BaselineResult:
    """The paper's robust LM (or traditional LM with ``robust=False``).

    Args:
        session: the measurements.
        robust: Huber weights and the L2 term; False gives plain LM.
        delta_sigmas: Huber threshold in units of the component's sigma.
        lam: the L2 regularisation coefficient (eq. 27).
        max_iterations: at most.
        tol: stop when the step is below this (mm).
    """
    deg = np.rad2deg(1.0)
    sigma = session.noise.pose_sigmas * np.array([1, 1, 1, deg, deg, deg])
    lam = lam if robust else 0.0
    theta = np.zeros(N_PARAMS)

    def weights(r: np.ndarray) -> np.ndarray:
        if not robust:
            return np.ones_like(r)
        a = np.abs(r) / (delta_sigmas * sigma)
        return np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-300))

    def cost(r: np.ndarray, th: np.ndarray) -> float:
        if not np.all(np.isfinite(r)):
            return np.inf
        d = delta_sigmas * sigma
        a = np.abs(r)
        rho = np.where(a <= d, 0.5 * r**2, d * a - 0.5 * d**2) if robust else 0.5 * r**2
        return float(rho.sum() + 0.5 * lam * th @ th)

    r, J = pose_residuals(session, theta, deg)
    current = cost(r, theta)
    mu = None
    for it in range(1, max_iterations + 1):
        w = weights(r).reshape(-1)
        A = J.reshape(-1, N_PARAMS)
        H = A.T @ (A * w[:, None])
        g = A.T @ (w * r.reshape(-1))
        if mu is None:
            mu = 1e-3 * float(np.max(np.diag(H)))
        while True:
            step = -np.linalg.solve(H + (mu + lam) * np.eye(N_PARAMS), g + lam * theta)
            r_new, J_new = pose_residuals(session, theta + step, deg)
            new = cost(r_new, theta + step)
            if new < current:
                mu /= 10.0
                break
            mu *= 10.0
            if mu > 1e20:
                # no step decreases the cost: a minimum to working precision
                # once at least one step was taken
                converged = it > 1
                return BaselineResult(theta, session.geometry.with_parameters(theta), converged, it, "no descent")
        theta, r, J, current = theta + step, r_new, J_new, new
        if np.max(np.abs(step)) < tol:
            return BaselineResult(theta, session.geometry.with_parameters(theta), True, it)
    return BaselineResult(theta, session.geometry.with_parameters(theta), False, max_iterations, "max iterations")


class _PoseResiduals:
    """Whitened pose residuals and their Jacobian, computed once per parameter vector.

    What a careful user of ``least_squares`` writes: scipy asks for ``fun(x)`` and then
    ``jac(x)`` at the same x, so both come from one FK solve, and each FK starts from
    the previous solution (a few Newton steps instead of a solve from the measured pose).
    """

    def __init__(self, session: Session):
        self.session = session
        self.sigma = session.noise.pose_sigmas
        self.start = session.poses.copy()
        self._x: bytes | None = None

    def _evaluate(self, theta: np.ndarray) -> None:
        key = theta.tobytes()
        if key == self._x:
            return
        model = self.session.geometry.with_parameters(theta)
        fk = forward_kinematics(model, self.session.leg_lengths, initial=self.start)
        reached = np.where(fk.converged[:, None], fk.poses, self.session.poses)
        self.start = reached
        r = self.session.poses - fk.poses
        self.r = np.nan_to_num((r / self.sigma).reshape(-1), nan=1e6)
        self.J = (-pose_sensitivity(model, reached) / self.sigma[None, :, None]).reshape(-1, theta.size)
        self._x = key

    def fun(self, theta: np.ndarray) -> np.ndarray:
        self._evaluate(theta)
        return self.r

    def jac(self, theta: np.ndarray) -> np.ndarray:
        self._evaluate(theta)
        return self.J


def scipy_huber(session: Session, f_scale: float = 1.345, max_nfev: int = 200) -> BaselineResult:
    """``scipy.optimize.least_squares(loss="huber")`` on whitened pose residuals.

    Args:
        session: the measurements.
        f_scale: Huber threshold in whitened units (scipy's soft margin).
        max_nfev: function evaluations at most.
    """
    residuals = _PoseResiduals(session)
    out = least_squares(
        residuals.fun, np.zeros(N_PARAMS), jac=residuals.jac, loss="huber", f_scale=f_scale, max_nfev=max_nfev
    )
    theta = out.x
    return BaselineResult(theta, session.geometry.with_parameters(theta), bool(out.success), int(out.nfev), out.message)
