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
from typing import TYPE_CHECKING, Any

import numpy as np

from factors.problem.core import CalibrationProblem, State
from factors.solve import noise
from factors.solve.gauss_newton import CONVERGED, ITERATION_LIMIT, Loss, Termination, kept_components, solve
from factors.solve.noise import NoiseEstimate
from factors.thresholds import (
    HUBER_6D_K,
    HUBER_K,
    HUBER_TOL,
    HUBER_TOL_LEARNING,
    MAX_NOISE_ROUNDS,
    MAX_RESELECTIONS,
    OUTLIER_NORM_6D,
    TUKEY_C,
)
from kinematics.noise import Noise

if TYPE_CHECKING:  # the options are passed in, never imported at run time (options import the thresholds)
    from factors.options import CalibrationOptions

__all__ = [
    "HUBER_6D_K",
    "HUBER_K",
    "MAX_RESELECTIONS",
    "OUTLIER_NORM_6D",
    "TUKEY_C",
    "huber_weights",
    "kept_components",
    "robust_weights",
    "tukey_weights",
]


def huber_weights(e: np.ndarray, k: float = HUBER_K) -> np.ndarray:
    """IRLS weights ``min(1, k / |e|)`` of whitened residuals ``e`` (any shape)."""
    return Loss("huber", k).weight(e)


def tukey_weights(e: np.ndarray, c: float = TUKEY_C) -> np.ndarray:
    """IRLS weights ``(1 - (e/c)^2)^2`` inside ``|e| < c``, zero beyond (any shape)."""
    return Loss("tukey", c).weight(e)


# --- the robust-weights stage ---------------------------------------------------------------


@dataclass(frozen=True)
class RobustOutcome:
    """What the robust stage decided.

    Attributes:
        state: the estimate the final solve starts from: the Tukey solution (declared noise) or the kept set's
            least-squares solution at the last noise scales but one (learned noise).
        weights: (N, 6) component weights: 1 kept, 0 rejected (ones for non-robust methods).
        iterations: linear solves per sub-stage (``huber_irls``, ``tukey_irls``; ``gauss_newton`` when the
            kernel polishes between the noise rounds instead of LM).
        noise: declared and estimated noise (what the later stages use is the problem's noise).
        terminations: how each sub-stage stopped (:class:`factors.solve.gauss_newton.Termination`); ``noise_rounds``
            says whether the learned scales settled.
    """

    state: State
    weights: np.ndarray
    iterations: dict[str, int] = field(default_factory=dict)
    noise: NoiseEstimate | None = None
    terminations: dict[str, Termination] = field(default_factory=dict)

    @property
    def settled(self) -> bool:
        """The final kept set settled and its polish converged (ones for non-robust methods)."""
        final = self.terminations.get("gauss_newton")
        return final is None or final.converged

    def warnings(self) -> list[str]:
        """One sentence per sub-stage that did not stop by its tolerance."""
        names = {
            "huber_irls": "the Huber stage",
            "tukey_irls": "the Tukey stage",
            "gauss_newton": "the kept-set polish",
            "noise_rounds": "learning the noise",
        }
        return [
            f"{names.get(stage, stage)} did not converge: {t.message}"
            for stage, t in self.terminations.items()
            if not t.converged
        ]


class _Stages:
    """Runs the kernel for the robust stage and records each sub-stage's solves and termination."""

    def __init__(self, problem: CalibrationProblem, options: CalibrationOptions):
        self.problem, self.options = problem, options
        self.iterations: dict[str, int] = {"huber_irls": 0, "tukey_irls": 0}
        self.terminations: dict[str, Termination] = {}

    def run(self, stage: str, state: State, loss: Loss, **kwargs: Any):
        out = solve(self.problem, state, loss, max_reweightings=self.options.irls_max_iterations, **kwargs)
        self.iterations[stage] = self.iterations.get(stage, 0) + out.termination.solves
        self.terminations[stage] = out.termination
        return out

    def kept(self, state: State) -> np.ndarray:
        """(N, 6) the kept set at ``state``: components within ``tukey_c`` at the problem's current noise."""
        return kept_components(self.problem.whitened(state), self.options.tukey_c)

    def settle_pair(self, state: State, weights: np.ndarray) -> tuple[State, np.ndarray]:
        """The kept set at ``state``, polished by the kernel's Gauss-Newton and decided again until it settles
        (``weights`` is decided again at ``state`` first); (state, weights)."""
        c = self.options.tukey_c
        out = self.run("gauss_newton", state, Loss("fixed"), kept_set_c=c, tol=HUBER_TOL, max_linearizations=8)
        return out.state, out.weights


Polish = Callable[[State, np.ndarray], tuple[State, np.ndarray]]


@dataclass(frozen=True)
class WarmStart:
    """A start for the robust stage from a solved nested model (``--terms auto``).

    Attributes:
        state: its solution mapped onto this problem's unknowns (:meth:`CalibrationProblem.state_from`).
        noise: its learned noise (mm, deg), or None (declared noise: nothing learned).
    """

    state: State
    noise: Noise | None = None


def robust_weights(
    problem: CalibrationProblem,
    state: State,
    options: CalibrationOptions,
    polish: Polish | None = None,
    warm: WarmStart | None = None,
) -> RobustOutcome:
    """Stage 2 of :func:`factors.solve.pipeline.calibrate`: which pose components to keep (and the noise).

    ``robust``: Huber IRLS (``k = 1.345``) from the start, then Tukey IRLS
    (``c = tukey_c``) from the Huber solution; components beyond ``c`` are
    rejected, the rest kept at weight 1. With the declared noise that is all:
    GTSAM's LM then solves the kept set from the Tukey solution
    (:mod:`factors.solve.lm`, which decides it again until it settles). With
    ``estimate_noise`` the noise scales are learned (:mod:`factors.solve.noise`):
    a MAD start after Huber, Tukey at that scale, then, alternately, the kept
    set's least-squares solution (``polish``: decided again at its solution until
    it settles) and a variance-component step, until the scales settle within
    0.1 %; the state returned is the solution at the last scales but one.
    ``polish(state, weights) -> (state, weights)`` is the pipeline's LM
    (:class:`factors.solve.lm.LMPolish`); without it the numpy kernel's Gauss-Newton.
    Other methods keep every component and the declared noise. The IRLS sub-stages
    are :func:`factors.solve.gauss_newton.solve`; how each stopped is in ``terminations``.

    ``warm`` (``--terms auto``): start at a nested model's solution and noise instead; the IRLS sub-stages (their
    work: a robust start) are skipped, the kept set decided there and the noise rounds run from its noise.
    """
    declared = problem.noise
    ones = np.ones((problem.n_samples, 6))
    if options.method != "robust":
        return RobustOutcome(state, ones, noise=NoiseEstimate(declared=declared, estimated=declared, learned=False))
    stages = _Stages(problem, options)
    learn = options.estimate_noise
    state = _irls_start(problem, stages, state, options) if warm is None else _warm_start(problem, warm, learn)
    if not learn:  # LM polishes the kept set of the Tukey solution (and decides it again at its own)
        estimate = NoiseEstimate(declared=declared, estimated=declared, learned=False)
        return RobustOutcome(state, stages.kept(state), stages.iterations, estimate, stages.terminations)
    polish = polish or stages.settle_pair
    state, weights = polish(state, stages.kept(state))
    redundancy: dict[str, float] = {}
    rounds, scales_settled = 0, False
    while rounds < MAX_NOISE_ROUNDS and not scales_settled:
        rounds += 1
        scales_settled, redundancy = noise.update(problem, state, weights, declared)
        if scales_settled:  # the settled scales' solution is the final solve's
            break
        # the kept set decided again at the new scales, at the least-squares solution of the kept set
        state, weights = polish(state, stages.kept(state))
    stages.terminations["noise_rounds"] = _noise_termination(scales_settled, rounds)
    fixed = noise.fixed_groups(declared, redundancy)
    if fixed:  # too little redundancy to learn these: back to the declared sigmas
        problem.set_noise(noise.restore(problem.noise, declared, fixed), state)
    estimate = NoiseEstimate(
        declared=declared, estimated=problem.noise, learned=True, redundancy=redundancy, fixed=fixed, iterations=rounds
    )
    return RobustOutcome(state, stages.kept(state), stages.iterations, estimate, stages.terminations)


def _warm_start(problem: CalibrationProblem, warm: WarmStart, learn: bool) -> State:
    """The warm start's state, the whitening evaluated there and (learning) its noise set."""
    problem.update_whitening(warm.state)
    if learn and warm.noise is not None:
        problem.set_noise(warm.noise, warm.state)
    return warm.state


def _irls_start(problem: CalibrationProblem, stages: _Stages, state: State, options: CalibrationOptions) -> State:
    """Huber IRLS from ``state``, the MAD start of the noise when it is learned, Tukey IRLS: the Tukey solution."""
    learn = options.estimate_noise
    # learning restarts Tukey at the learned scale: the Huber start need not be as tight
    huber = stages.run(
        "huber_irls", state, Loss("huber", options.effective_huber_k), tol=HUBER_TOL_LEARNING if learn else HUBER_TOL
    )
    state = huber.state
    problem.update_whitening(state)
    if learn:
        problem.set_noise(noise.mad_start(problem, state, problem.noise), state)
    return stages.run("tukey_irls", state, Loss("tukey", options.tukey_c)).state


def _noise_termination(settled: bool, rounds: int) -> Termination:
    if settled:
        return Termination(status=CONVERGED, message=f"the noise scales settled within 0.1 % in {rounds} rounds")
    return Termination(
        status=ITERATION_LIMIT,
        message=f"iteration limit: the noise scales still moved by more than 0.1 % after {rounds} rounds",
    )
