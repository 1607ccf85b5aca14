"""Robust weights of whitened residual components, and the robust-weights stage (IRLS).

Residual components are whitened (unit variance on clean data). Huber
``k = 1.345`` is the textbook 95 %-efficiency constant. Tukey's biweight is used
with ``c = 3.5`` rather than the textbook 4.685: its solution only decides
which components to reject (those beyond ``c``; the final estimate is least
squares on the rest), and 3.5 costs a clean component a rejection probability
of only 4.7e-4 while catching impulses of 5 sigma, the paper's 0.5 mm impulse
at its high noise read as 1 sigma. Measured (``BENCHMARKS.md``, 20 paired
trials, high noise, +- = 1 sigma): c = 4.685 gave 1.20x the Cramer-Rao bound,
c = 4.0 1.02x, c = 3.5 0.97x; at mid noise all three are within 1 %.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from factors import noise
from factors.noise import NoiseEstimate
from factors.normal_equations import apply_jacobian, normal_equations
from factors.problem import CalibrationProblem, State

if TYPE_CHECKING:
    from factors.options import CalibrationOptions

HUBER_K = 1.345
TUKEY_C = 3.5
# 6-D Huber acts on the whitened norm, which is chi(6)-distributed on clean
# data (mean 2.35): a 1-D threshold would down-weight most clean samples.
# sqrt(scipy.stats.chi2.ppf(0.95, 6)), a literal so that the CLI does not import scipy.stats (tested)
HUBER_6D_K = 3.54846265920102
# Samples whose whitened 6-D norm exceeds this are flagged as outliers.
# sqrt(scipy.stats.chi2.ppf(0.999, 6)) (tested)
OUTLIER_NORM_6D = 4.738960274662083
# Times the kept set is decided again after a solve moved components across the threshold.
MAX_RESELECTIONS = 5
# Tukey, kept set and variance-component rounds while learning the noise.
MAX_NOISE_ROUNDS = 8


def huber_weights(e: np.ndarray, k: float = HUBER_K) -> np.ndarray:
    """IRLS weights ``min(1, k / |e|)`` of whitened residuals ``e`` (any shape)."""
    a = np.abs(e)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def tukey_weights(e: np.ndarray, c: float = TUKEY_C) -> np.ndarray:
    """IRLS weights ``(1 - (e/c)^2)^2`` inside ``|e| < c``, zero beyond (any shape)."""
    t = np.clip(1.0 - (e / c) ** 2, 0.0, None)
    return t * t


# --- the robust-weights stage ---------------------------------------------------------------


@dataclass(frozen=True)
class RobustOutcome:
    """What the robust stage decided.

    Attributes:
        state: the estimate on the kept components (Gauss-Newton polished).
        weights: (N, 6) component weights: 1 kept, 0 rejected (ones for non-robust methods).
        iterations: IRLS iterations per sub-stage (``huber_irls``, ``tukey_irls``, ``gauss_newton``).
        noise: declared and estimated noise (what the later stages use is the problem's noise).
    """

    state: State
    weights: np.ndarray
    iterations: dict[str, int] = field(default_factory=dict)
    noise: NoiseEstimate | None = None


def irls(
    problem: CalibrationProblem,
    state: State,
    weights: Callable[[np.ndarray], np.ndarray] | np.ndarray,
    max_iterations: int,
    max_relinearizations: int = 8,
    tol_mm: float = 1e-6,
) -> tuple[State, np.ndarray, int]:
    """Iteratively reweighted least squares on successive linearisations of ``problem``.

    Minimises ``sum rho(e) + priors`` with the weights ``weights(e)`` of the
    whitened residuals ``e`` (N, 6). Each linearisation is solved to ``tol_mm``
    in the unknowns (at most ``max_iterations`` reweightings), then the problem
    is relinearised, until a step is below ``tol_mm``. Fixed weights, an (N, 6)
    array, make this plain Gauss-Newton (one solve per linearisation).

    Returns:
        (the state, the (N, 6) weights at it, the number of solves).
    """
    fixed = isinstance(weights, np.ndarray)
    weight_fn = (lambda e: weights) if fixed else weights
    P = problem.prior_information
    total = 0
    for _ in range(max_relinearizations):
        ev = problem.evaluate(state, want_jacobian=True)
        e0 = problem.whiten(ev.r)
        x = state.prior_vector() - problem.prior_offset
        d = np.zeros(problem.n_unknowns)
        w = weight_fn(e0)
        for _ in range(1 if fixed else max_iterations):
            sw = np.sqrt(w)
            H, g = normal_equations(sw[:, :, None] * problem.W, ev.G, ev.P, sw * e0)
            d_new = -np.linalg.solve(H + P, g + P @ x)
            total += 1
            change = np.max(np.abs(d_new - d))
            d = d_new
            if fixed:
                break
            w = weight_fn(e0 + apply_jacobian(problem.W, ev.G, ev.P, d))
            if change < tol_mm:
                break
        state = state.retract(d)
        if np.max(np.abs(d)) < tol_mm:
            break
    return state, weight_fn(problem.whitened(state)), total


def robust_weights(problem: CalibrationProblem, state: State, options: CalibrationOptions) -> RobustOutcome:
    """Stage 2 of :func:`factors.solver.calibrate`: which pose components to keep (and the noise).

    ``robust``: Huber IRLS (``k = 1.345``) from the start, then Tukey IRLS
    (``c = tukey_c``) from the Huber solution; components beyond ``c`` are
    rejected, the rest kept at weight 1, and a Gauss-Newton polish on the kept
    set (the kept set decided again until it settles, at most ``MAX_RESELECTIONS``
    times) puts the estimate where GTSAM's LM starts. With ``estimate_noise`` the
    noise scales are learned on the way (:mod:`factors.noise`): a MAD start after
    Huber, Tukey and the kept set at that scale, then variance-component steps,
    each followed by the kept set decided again, until the scales settle within 0.1 %.
    Other methods keep every component and the declared noise.
    """
    declared = problem.noise
    ones = np.ones((problem.n_samples, 6))
    if options.method != "robust":
        return RobustOutcome(state, ones, noise=NoiseEstimate(declared, declared, learned=False))
    k, c, n_iter = options.effective_huber_k, options.tukey_c, options.irls_max_iterations
    stages: dict[str, int] = {"tukey_irls": 0, "gauss_newton": 0}
    learn = options.estimate_noise
    # learning restarts Tukey at the learned scale: the Huber start need not be as tight
    huber_tol = 1e-4 if learn else 1e-6
    state, _, stages["huber_irls"] = irls(problem, state, lambda e: huber_weights(e, k), n_iter, tol_mm=huber_tol)
    problem.update_whitening(state)
    if learn:
        problem.set_noise(noise.mad_start(problem, state, declared), state)
    state, _, stages["tukey_irls"] = irls(problem, state, lambda e: tukey_weights(e, c), n_iter)
    state, weights, stages["gauss_newton"] = _settle(problem, state, c, n_iter)
    if not learn:
        return RobustOutcome(state, weights, stages, NoiseEstimate(declared, declared, learned=False))
    redundancy: dict[str, float] = {}
    rounds = 0
    while rounds < MAX_NOISE_ROUNDS:
        rounds += 1
        settled, redundancy = noise.update(problem, state, weights, declared)
        # the kept set decided again at the new scales, at the least-squares solution of the kept set
        state, weights, solves = _settle(problem, state, c, n_iter, tol_mm=1e-6)
        stages["gauss_newton"] += solves
        if settled:
            break
    fixed = noise.fixed_groups(declared, redundancy)
    if fixed:  # too little redundancy to learn these: back to the declared sigmas
        problem.set_noise(noise.restore(problem.noise, declared, fixed), state)
    state, weights, solves = _settle(problem, state, c, n_iter)
    stages["gauss_newton"] += solves
    estimate = NoiseEstimate(declared, problem.noise, True, redundancy, fixed, rounds)
    return RobustOutcome(state, weights, stages, estimate)


def _settle(
    problem: CalibrationProblem, state: State, c: float, n_iter: int, tol_mm: float = 1e-9
) -> tuple[State, np.ndarray, int]:
    """Kept set at ``state``, polished by Gauss-Newton (to ``tol_mm``) and decided again until it settles."""
    weights = kept_components(problem.whitened(state), c)
    total = 0
    for _ in range(MAX_RESELECTIONS):
        # polish on the kept set; components that cross c on the way are decided again
        state, _, solves = irls(problem, state, weights, n_iter, tol_mm=tol_mm)
        total += solves
        settled = kept_components(problem.whitened(state), c)
        if np.array_equal(settled, weights):
            break
        weights = settled
    return state, weights, total


def kept_components(e: np.ndarray, c: float) -> np.ndarray:
    """(N, 6) binary weights: 1 where the whitened residual is within ``c``, else 0."""
    return (np.abs(e) <= c).astype(float)
