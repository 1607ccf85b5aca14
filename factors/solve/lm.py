"""Stage 3 of the pipeline: GTSAM Levenberg-Marquardt on the kept components, and its verdict.

The factor graph (:func:`factors.solve.leg_factor.build_graph`) is solved by GTSAM's
LM from the robust stage's estimate. For the ``robust`` method the kept set is
decided again at the LM solution (components within ``tukey_c``) and LM runs
again while it changes, at most ``MAX_RESELECTIONS`` times; LM often needs
0-1 iterations because the robust stage's Gauss-Newton polish already sits at
the optimum.

GTSAM's LM stops for three reasons: its error tolerances, ``max_iterations``, or
"cannot decrease error with maximum lambda" (which it does not tell apart from
the first). The verdict therefore does not trust the stop: the solution is
called converged only when the Gauss-Newton step still left at it is below
``OPTIMALITY_SIGMA`` posterior standard deviations
(:func:`factors.solve.gauss_newton.is_optimal`) and the kept set settled; otherwise
the status names why LM stopped (:data:`factors.solve.gauss_newton.TERMINATION_MESSAGES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.options import CalibrationOptions
from factors.problem.core import CalibrationProblem, State
from factors.solve.gauss_newton import (
    CONVERGED,
    COULD_NOT_DECREASE,
    ITERATION_LIMIT,
    SINGULAR,
    STALLED,
    TERMINATION_MESSAGES,
    UNSETTLED,
    Termination,
    is_optimal,
    kept_components,
)
from factors.solve.leg_factor import BatchEvaluator
from factors.thresholds import MAX_RESELECTIONS


@dataclass(frozen=True)
class LMOutcome:
    """Result of the LM stage.

    Attributes:
        state: the solution.
        values: the same as GTSAM Values (for the marginals).
        weights: (N, 6) the component weights the solution is for.
        termination: the verdict (module docstring); ``converged`` is its tolerance-based stop.
        iterations: LM iterations over all runs.
        final_error: GTSAM's graph error at the solution (half the weighted chi-square, priors included).
    """

    state: State
    values: gtsam.Values
    weights: np.ndarray
    termination: Termination
    iterations: int
    final_error: float

    @property
    def converged(self) -> bool:
        """A tolerance-based stop at the optimum, with the kept set settled."""
        return self.termination.converged


def lm_params(options: CalibrationOptions) -> gtsam.LevenbergMarquardtParams:
    """GTSAM LM parameters from the options (iterations, tolerances, initial damping)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(options.max_iterations))
    params.setRelativeErrorTol(options.relative_error_tol)
    params.setAbsoluteErrorTol(options.absolute_error_tol)
    params.setlambdaInitial(options.lambda_initial)
    return params


def verdict_weights(problem: CalibrationProblem, state: State, weights: np.ndarray, options: CalibrationOptions):
    """(N, 6) the weights whose least-squares optimum the solution should be (``huber``: GTSAM's per factor)."""
    if options.method != "huber":
        return weights
    from factors.solve.robust import huber_weights

    norms = np.linalg.norm(problem.whitened(state), axis=1)
    return np.repeat(huber_weights(norms, options.effective_huber_k)[:, None], weights.shape[1], axis=1)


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
    iterations, stop, reselections, settled = 0, CONVERGED, 0, True
    runs = MAX_RESELECTIONS if options.method == "robust" else 1
    params = lm_params(options)
    for run in range(runs):
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        values = optimizer.optimize()
        iterations += optimizer.iterations()
        stop = _stop_reason(optimizer, params, options)
        state = evaluator.state(values)
        if options.method != "robust":
            break
        new_weights = kept_components(problem.whitened(state), options.tukey_c)
        settled = bool(np.array_equal(new_weights, weights))
        if settled:
            break
        reselections = run + 1
        weights = new_weights
        evaluator.set_weights(weights)
    final_error = float(optimizer.error())
    termination = _termination(problem, state, weights, options, stop, settled, final_error, iterations, reselections)
    return LMOutcome(state, values, weights, termination, int(iterations), final_error)


def _stop_reason(optimizer, params: gtsam.LevenbergMarquardtParams, options: CalibrationOptions) -> int:
    """Why GTSAM's LM stopped: its tolerances (CONVERGED), the iteration limit, or the damping limit."""
    if optimizer.iterations() >= options.max_iterations:
        return ITERATION_LIMIT
    if optimizer.lambda_() >= params.getlambdaUpperBound():
        return COULD_NOT_DECREASE
    return CONVERGED


def _termination(problem, state, weights, options, stop, settled, final_error, iterations, reselections):
    """The LM stage's verdict (module docstring)."""
    if not (np.all(np.isfinite(state.theta)) and np.isfinite(final_error)):
        return Termination(SINGULAR, "LM produced non-finite values", iterations, iterations, reselections)
    if not settled:
        message = f"{TERMINATION_MESSAGES[UNSETTLED]} (after {reselections} reselections of the LM stage)"
        return Termination(UNSETTLED, message, iterations, iterations, reselections)
    optimal, distance = is_optimal(problem, state, verdict_weights(problem, state, weights, options))
    how = {
        CONVERGED: "GTSAM LM stopped by its error tolerances",
        ITERATION_LIMIT: f"GTSAM LM reached max_iterations ({options.max_iterations})",
        COULD_NOT_DECREASE: "GTSAM LM could not decrease the error at its maximum damping",
    }[stop]
    detail = f"{how}; the Gauss-Newton step left is {distance:.2g} posterior sigma"
    if optimal:
        return Termination(CONVERGED, f"converged: {detail}", iterations, iterations, reselections)
    status = STALLED if stop == CONVERGED else stop
    return Termination(status, f"{TERMINATION_MESSAGES[status]} ({detail})", iterations, iterations, reselections)
