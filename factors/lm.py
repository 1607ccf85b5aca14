"""Stage 3 of the pipeline: GTSAM Levenberg-Marquardt on the kept components.

The factor graph (:func:`factors.leg_factor.build_graph`) is solved by GTSAM's
LM from the robust stage's estimate. For the ``robust`` method the kept set is
decided again at the LM solution (components within ``tukey_c``) and LM runs
again while it changes, at most ``MAX_RESELECTIONS`` times; LM often needs
0-1 iterations because the robust stage's Gauss-Newton polish already sits at
the optimum.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.leg_factor import BatchEvaluator
from factors.options import CalibrationOptions
from factors.problem import State
from factors.robust import MAX_RESELECTIONS, kept_components


@dataclass(frozen=True)
class LMOutcome:
    """Result of the LM stage.

    Attributes:
        state: the solution.
        values: the same as GTSAM Values (for the marginals).
        weights: (N, 6) the component weights the solution is for.
        converged: LM stopped by its tolerances, not by ``max_iterations``, with finite values.
        iterations: LM iterations over all runs.
        final_error: GTSAM's graph error at the solution (half the weighted chi-square, priors included).
    """

    state: State
    values: gtsam.Values
    weights: np.ndarray
    converged: bool
    iterations: int
    final_error: float


def lm_params(options: CalibrationOptions) -> gtsam.LevenbergMarquardtParams:
    """GTSAM LM parameters from the options (iterations, tolerances, initial damping)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(options.max_iterations))
    params.setRelativeErrorTol(options.relative_error_tol)
    params.setAbsoluteErrorTol(options.absolute_error_tol)
    params.setlambdaInitial(options.lambda_initial)
    return params


def solve_lm(
    graph: gtsam.NonlinearFactorGraph,
    evaluator: BatchEvaluator,
    state: State,
    weights: np.ndarray,
    options: CalibrationOptions,
) -> LMOutcome:
    """Run GTSAM LM on ``graph`` from ``state`` with the factors weighted by ``weights`` (N, 6)."""
    problem = evaluator.problem
    evaluator.set_weights(weights)
    values = evaluator.values(state)
    converged, iterations = True, 0
    runs = MAX_RESELECTIONS if options.method == "robust" else 1
    for _ in range(runs):
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params(options))
        values = optimizer.optimize()
        iterations += optimizer.iterations()
        converged = optimizer.iterations() < options.max_iterations
        state = evaluator.state(values)
        if options.method != "robust":
            break
        new_weights = kept_components(problem.whitened(state), options.tukey_c)
        if np.array_equal(new_weights, weights):
            break
        weights = new_weights
        evaluator.set_weights(weights)
    final_error = float(optimizer.error())
    finite = bool(np.all(np.isfinite(state.theta)) and np.isfinite(final_error))
    return LMOutcome(state, values, weights, bool(converged and finite), int(iterations), final_error)
