"""Stage 4 of the pipeline: the joint covariance of the unknowns, and how far the solution is from the optimum.

Both come from one linearisation of the final graph at LM's solution
(:func:`final_linearization`): GTSAM's ``GaussianFactorGraph.hessian`` gives the
information ``H`` and the information vector ``eta`` of the parameters (in the
preconditioned variable) and the registration poses; the covariance is ``H^-1``
by Cholesky (``gtsam.Marginals`` computes the same from the same linearisation
and is the tests' oracle: it linearised the graph once more, 0.1 s at 5,000
samples), and the Gauss-Newton step left, ``sqrt(eta^T H^-1 eta)`` posterior
sigma, is LM's verdict (:mod:`factors.solve.lm`). Should the Cholesky fail,
the information is inverted through its eigendecomposition with a relative
cut-off; a truly singular system gives NaN and says so. The covariance is mapped
from GTSAM's preconditioned variable back to the parameters (mm^2; registration
tangents rad and mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.solve.leg_factor import BatchEvaluator
from factors.thresholds import LSTSQ_RCOND

CHOLESKY = "inverse of the information of GTSAM's final linearisation (Cholesky)"
EIGEN = "inverse of the information of GTSAM's final linearisation (eigendecomposition: ill-conditioned)"
UNAVAILABLE = "unavailable (singular information)"


@dataclass(frozen=True)
class FinalLinearization:
    """The final graph linearised at the solution.

    Attributes:
        information: (n_u, n_u) ``H`` in GTSAM's variables (preconditioned parameters, then pose tangents).
        eta: (n_u,) ``-J^T e``: the Gauss-Newton step is ``H^-1 eta``.
    """

    information: np.ndarray
    eta: np.ndarray

    def step(self) -> np.ndarray:
        """(n_u,) the Gauss-Newton step ``H^+ eta`` in GTSAM's variables (tangent of each pose)."""
        return np.linalg.lstsq(self.information, self.eta, rcond=LSTSQ_RCOND)[0]

    def step_sigma(self) -> float:
        """The Gauss-Newton step left, in posterior standard deviations ``sqrt(eta^T H^+ eta)`` (inf if not finite)."""
        value = float(np.sqrt(max(float(self.eta @ self.step()), 0.0)))
        return value if np.isfinite(value) else float("inf")

    def covariance(self) -> tuple[np.ndarray, str]:
        """(n_u, n_u) ``H^-1`` in GTSAM's variables and how it was computed (NaN when singular)."""
        H = self.information
        try:
            L = np.linalg.cholesky(H)
            Linv = np.linalg.solve(L, np.eye(H.shape[0]))
            return Linv.T @ Linv, CHOLESKY
        except np.linalg.LinAlgError:
            pass
        w, V = np.linalg.eigh(0.5 * (H + H.T))
        if not np.all(np.isfinite(w)) or w[0] <= w[-1] * LSTSQ_RCOND:
            return np.full(H.shape, np.nan), UNAVAILABLE
        return (V / w) @ V.T, EIGEN


def final_linearization(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, keys: list[int]) -> FinalLinearization:
    """The graph linearised at ``values``: its information and information vector over ``keys`` in that order."""
    ordering = gtsam.Ordering()
    for key in keys:
        ordering.push_back(key)
    H, eta = graph.linearize(values).hessian(ordering)
    return FinalLinearization(np.asarray(H), np.asarray(eta))


def joint_covariance(linear: FinalLinearization, evaluator: BatchEvaluator) -> tuple[np.ndarray, str]:
    """(n_u, n_u) covariance of [theta, registration tangents] and how it was computed."""
    phi, method = linear.covariance()
    if evaluator.problem.pose_keys and method != UNAVAILABLE:
        method += " (joint with " + ", ".join(evaluator.problem.pose_names) + ")"
    return evaluator.covariance_of_state(phi), method
