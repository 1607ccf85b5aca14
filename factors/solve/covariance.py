"""Stage 4 of the pipeline: the joint covariance of the unknowns at the solution.

``gtsam.Marginals`` (Cholesky of the linearised graph) on the leg variables and
the registration poses. Should it find the system indeterminate
(preconditioning makes that rare), the same linearised graph is inverted
through the SVD of its whitened Jacobian, whose condition number is the square
root of the information's; a truly singular system gives NaN and says so.
The covariance is mapped from GTSAM's preconditioned variables back to the
parameters (mm^2; registration tangents rad and mm).
"""

from __future__ import annotations

import gtsam
import numpy as np

from factors.solve.leg_factor import LEG_KEYS, BatchEvaluator
from factors.thresholds import LSTSQ_RCOND

MARGINALS = "gtsam.Marginals"


def joint_covariance(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, evaluator: BatchEvaluator
) -> tuple[np.ndarray, str]:
    """(n_u, n_u) covariance of [theta, registration tangents] and how it was computed."""
    keys = [*LEG_KEYS, *evaluator.problem.pose_keys]
    try:
        phi = gtsam.Marginals(graph, values).jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()
        method = MARGINALS
    except RuntimeError:
        ordering = gtsam.Ordering()
        for key in keys:
            ordering.push_back(key)
        A, _ = graph.linearize(values).jacobian(ordering)
        _, s, Vt = np.linalg.svd(A, full_matrices=False)
        if s[-1] <= s[0] * LSTSQ_RCOND:
            n = A.shape[1]
            return np.full((n, n), np.nan), "unavailable (singular information)"
        phi = (Vt.T / s**2) @ Vt
        method = "svd of the linearised graph (Marginals: ill-conditioned)"
    if evaluator.problem.pose_keys and method == MARGINALS:
        method += " (joint with " + ", ".join(evaluator.problem.pose_names) + ")"
    return evaluator.covariance_of_state(phi), method
