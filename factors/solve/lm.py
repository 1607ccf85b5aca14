"""Stage 3 of the pipeline: GTSAM Levenberg-Marquardt on the kept components, and its verdict.

The factor graph (:func:`factors.solve.leg_factor.build_graph`) is solved by GTSAM's
LM: every least-squares solve of the kept set after the robust stage's IRLS has
decided it (:class:`LMPolish`, the robust stage's ``polish`` between its noise
rounds), and the final one (:func:`solve_lm` with its verdict). For the ``robust``
method the kept set is decided again at each LM solution (components within
``tukey_c``) and LM runs again while it changes, at most ``MAX_RESELECTIONS`` times.

GTSAM's LM stops for three reasons: its error tolerances, ``max_iterations``, or
"cannot decrease error with maximum lambda" (which it does not tell apart from
the first). The verdict therefore does not trust the stop: the graph is linearised
once more at the solution (:func:`factors.solve.covariance.final_linearization`, the
same linearisation gives the covariance) and the solution is called converged only
when the Gauss-Newton step still left is below ``OPTIMALITY_SIGMA`` posterior
standard deviations and the kept set settled; otherwise the status names why LM
stopped (:data:`factors.solve.gauss_newton.TERMINATION_MESSAGES`). A converged
solution then takes that last Gauss-Newton step: LM accepts a step only when the
graph's error falls, and at ~1e-5 posterior sigma from the optimum the fall
(~1e-10) is below the error's rounding (a sum of hundreds of squares of residuals
of ~600 mm legs), so LM alone stops 1e-7 - 1e-5 sigma short where the kernel,
which tests the step, reaches 1e-10.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from factors.options import CalibrationOptions
from factors.problem.core import CalibrationProblem, State
from factors.solve.covariance import FinalLinearization, final_linearization
from factors.solve.gauss_newton import (
    CONVERGED,
    COULD_NOT_DECREASE,
    ITERATION_LIMIT,
    SINGULAR,
    STALLED,
    TERMINATION_MESSAGES,
    UNSETTLED,
    Termination,
    kept_components,
)
from factors.solve.leg_factor import BatchEvaluator, build_graph
from factors.thresholds import MAX_RESELECTIONS, NOISE_ROUND_ITERATIONS, OPTIMALITY_SIGMA


@dataclass(frozen=True)
class LMOutcome:
    """Result of the LM stage.

    Attributes:
        state: the solution.
        values: the same as GTSAM Values.
        weights: (N, 6) the component weights the solution is for.
        termination: the verdict (module docstring); ``converged`` is its tolerance-based stop.
        iterations: LM iterations over all runs.
        final_error: GTSAM's graph error at the solution (half the weighted chi-square, priors included).
        linear: the graph linearised at the solution (the verdict's step and the covariance); None for a solve
            without the verdict.
    """

    state: State
    values: gtsam.Values
    weights: np.ndarray
    termination: Termination
    iterations: int
    final_error: float
    linear: FinalLinearization | None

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
    verdict: bool = True,
) -> LMOutcome:
    """Run GTSAM LM on ``graph`` from ``state`` with the factors weighted by ``weights`` (N, 6).

    ``verdict``: linearise once more at the solution for the verdict and the covariance, and take that
    linearisation's last Gauss-Newton step when converged (module docstring); without it (a solve between
    two noise rounds, ``NOISE_ROUND_ITERATIONS`` iterations) ``linear`` is None and the termination is
    GTSAM's stop alone.
    """
    problem = evaluator.problem
    evaluator.set_weights(weights)  # also reads the problem's current whitening
    values = evaluator.values(state)
    iterations, stop, reselections, settled = 0, CONVERGED, 0, True
    runs = MAX_RESELECTIONS if options.method == "robust" else 1
    params = lm_params(options)
    if not verdict:
        params.setMaxIterations(min(options.max_iterations, NOISE_ROUND_ITERATIONS))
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
    if not verdict:
        termination = Termination(
            status=stop,
            message=TERMINATION_MESSAGES[stop],
            solves=iterations,
            linearizations=iterations,
            reselections=reselections,
        )
        return LMOutcome(state, values, weights, termination, int(iterations), final_error, None)
    linear = final_linearization(graph, values, evaluator.keys)
    termination = _termination(state, options, linear, stop, settled, final_error, iterations, reselections)
    if termination.converged:  # LM's error test cannot resolve steps below ~1e-5 sigma: take the last one
        values = values.retract(_vector_values(linear.step(), evaluator))
        state = evaluator.state(values)
    return LMOutcome(state, values, weights, termination, int(iterations), final_error, linear)


class LMPolish:
    """GTSAM's LM as the robust stage's ``polish`` (:func:`factors.solve.robust.robust_weights`): the kept set's
    least-squares solution at the problem's current noise, the kept set decided again until it settles.

    The graph is built at the first call, preconditioned at that state and weights, and serves every later
    solve (the weights and the whitening are read at each). ``iterations`` sums LM's iterations.
    """

    def __init__(self, problem: CalibrationProblem, options: CalibrationOptions, noise_model=None):
        self.problem, self.options, self.noise_model = problem, options, noise_model
        self.graph: gtsam.NonlinearFactorGraph | None = None
        self.evaluator: BatchEvaluator | None = None
        self.iterations = 0
        self.seconds = 0.0  # wall time in LM (the robust stage's timing excludes it)
        self.unconverged: list[str] = []  # how solves between noise rounds stopped when not by the tolerance

    def _build(self, state: State, weights: np.ndarray) -> None:
        T = self.problem.preconditioner(state, weights)
        self.evaluator = BatchEvaluator(self.problem, T, origin=state.theta)
        self.graph = build_graph(self.evaluator, self.noise_model)

    def __call__(self, state: State, weights: np.ndarray) -> tuple[State, np.ndarray]:
        """(state, weights): LM's solution of the kept set ``weights`` (N, 6) from ``state``, and its kept set."""
        out = self.solve(state, weights, verdict=False)
        if not out.termination.converged:
            self.unconverged.append(out.termination.message)
        return out.state, out.weights

    def solve(self, state: State, weights: np.ndarray, verdict: bool = True) -> LMOutcome:
        """:func:`solve_lm` on the (first call: new) graph."""
        start = time.perf_counter()
        if self.graph is None:
            self._build(state, weights)
        out = solve_lm(self.graph, self.evaluator, state, weights, self.options, verdict)
        self.iterations += out.iterations
        self.seconds += time.perf_counter() - start
        return out


def _vector_values(delta: np.ndarray, evaluator: BatchEvaluator) -> gtsam.VectorValues:
    """GTSAM's VectorValues of a step (n_u,) over the evaluator's keys (parameters, then 6 per pose)."""
    out, n = gtsam.VectorValues(), evaluator.T.shape[1]
    out.insert(evaluator.keys[0], delta[:n])
    for j, key in enumerate(evaluator.keys[1:]):
        out.insert(key, delta[n + 6 * j : n + 6 * j + 6])
    return out


def _stop_reason(optimizer, params: gtsam.LevenbergMarquardtParams, options: CalibrationOptions) -> int:
    """Why GTSAM's LM stopped: its tolerances (CONVERGED), the iteration limit, or the damping limit."""
    if optimizer.iterations() >= options.max_iterations:
        return ITERATION_LIMIT
    if optimizer.lambda_() >= params.getlambdaUpperBound():
        return COULD_NOT_DECREASE
    return CONVERGED


def _termination(state, options, linear: FinalLinearization, stop, settled, final_error, iterations, reselections):
    """The LM stage's verdict (module docstring)."""
    counts = {"solves": iterations, "linearizations": iterations, "reselections": reselections}
    if not (np.all(np.isfinite(state.theta)) and np.isfinite(final_error)):
        return Termination(status=SINGULAR, message="LM produced non-finite values", **counts)
    if not settled:
        message = f"{TERMINATION_MESSAGES[UNSETTLED]} (after {reselections} reselections of the LM stage)"
        return Termination(status=UNSETTLED, message=message, **counts)
    distance = linear.step_sigma()
    how = {
        CONVERGED: "GTSAM LM stopped by its error tolerances",
        ITERATION_LIMIT: f"GTSAM LM reached max_iterations ({options.max_iterations})",
        COULD_NOT_DECREASE: "GTSAM LM could not decrease the error at its maximum damping",
    }[stop]
    detail = f"{how}; the Gauss-Newton step left is {distance:.2g} posterior sigma"
    if distance <= OPTIMALITY_SIGMA:
        return Termination(status=CONVERGED, message=f"converged: {detail}", **counts)
    status = STALLED if stop == CONVERGED else stop
    return Termination(status=status, message=f"{TERMINATION_MESSAGES[status]} ({detail})", **counts)
