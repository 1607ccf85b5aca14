"""The solved problem linearised at its solution: what the adequacy checks share.

At the solution ``x`` of a calibration the whitened residuals are ``e`` (N, 6),
their Jacobian with respect to every unknown is ``A`` (N, 6, n_u) (parameters
and registration tangents), the robust stage's component weights ``w`` (N, 6)
and the information ``H = A^T diag(w) A + P`` (priors and gauge included). The
whitened residual of sample n is its pose misfit in units of the noise: ``K_n e_n``
is that misfit in mm and rad, with ``K_n = (W_n J_n)^-1`` (``diag(sigma)`` when
the legs are exact; :mod:`kinematics.leg_noise`). Both checks (cross-validation,
:mod:`factors.accuracy.cross_validation`; structure tests, :mod:`factors.accuracy.structure_tests`)
work on this and never change the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factors.problem.core import CalibrationProblem, State
from factors.problem.normal_equations import dense_jacobian


@dataclass(frozen=True)
class CalibrationFit:
    """A solved calibration as the checks (and a warm start) take it: the problem (its final noise whitens),
    the solution and the final (N, 6) component weights (1 kept, 0 rejected)."""

    problem: CalibrationProblem
    state: State
    weights: np.ndarray

    def linearize(self, variance_factor: float) -> Linearized:
        """:meth:`Linearized.at` this solution."""
        return Linearized.at(self.problem, self.state, self.weights, variance_factor)

    def variance_factor(self, e: np.ndarray | None = None) -> tuple[float, int]:
        """(``sum(e_kept^2) / dof``, about 1 when the noise model is right (NaN without redundancy); ``dof`` =
        kept components minus free unknowns); ``e``: the (N, 6) whitened residuals at the solution, if at hand."""
        problem, kept = self.problem, self.weights > 0
        dof = int(kept.sum()) - (problem.n_unknowns - problem.n_gauge)
        e = problem.whitened(self.state) if e is None else e
        return (float(np.sum(e[kept] ** 2) / dof) if dof > 0 else float("nan")), dof


@dataclass(frozen=True)
class Linearized:
    """The problem at its solution (module docstring).

    Attributes:
        problem: the solved problem; state: its solution.
        e: (N, 6) whitened residuals; A: (N, 6, n_u) their Jacobian (unweighted).
        w: (N, 6) component weights; H: (n_u, n_u) information with priors; g: (n_u,) gradient there.
        K: (N, 6, 6) whitened -> pose-space (mm, rad) map per sample.
        s2: the variance factor the statistics are divided by (1 when it is not finite).
    """

    problem: CalibrationProblem
    state: State
    e: np.ndarray
    A: np.ndarray
    w: np.ndarray
    H: np.ndarray
    g: np.ndarray
    K: np.ndarray
    s2: float

    @classmethod
    def at(cls, problem: CalibrationProblem, state: State, weights: np.ndarray, variance_factor: float) -> Linearized:
        """Linearise ``problem`` at ``state`` with the final component ``weights`` (N, 6)."""
        H, g, ev = problem.information(state, weights)
        A = dense_jacobian(problem.W, ev.G, ev.P)
        K = np.linalg.inv(problem.W @ problem.measurement_J)
        s2 = float(variance_factor) if np.isfinite(variance_factor) and variance_factor > 0 else 1.0
        return cls(problem, state, problem.whiten(ev.r), A, weights, H, g, K, s2)

    @property
    def kept(self) -> np.ndarray:
        """(N, 6) components the robust stage kept."""
        return self.w > 0

    @property
    def clean(self) -> np.ndarray:
        """(N,) samples with every component kept."""
        return self.kept.all(axis=1)

    def fold_information(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H_F, g_F): the data information and gradient the samples ``rows`` contribute (weighted as in H)."""
        sw = np.sqrt(self.w[rows])
        A = sw[:, :, None] * self.A[rows]
        A2 = A.reshape(-1, A.shape[2])
        return A2.T @ A2, A2.T @ (sw * self.e[rows]).reshape(-1)

    def pose_space(self, whitened: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(n, 6, ...) whitened vectors (n, 6, ...) of samples ``rows`` in mm and rad."""
        return np.einsum("nij,nj...->ni...", self.K[rows], whitened)
