"""Calibrate a Session: the estimation pipeline.

``calibrate`` is the one public entry point. It runs named stages, each in its
own module, on a :class:`factors.problem.CalibrationProblem` that a graph
builder made from the session (:mod:`factors.base_frame` or
:mod:`factors.tracker_frame`):

1. input checks (:mod:`factors.checks`);
2. robust weights (:mod:`factors.robust`): which pose components to keep;
3. GTSAM Levenberg-Marquardt on the kept set (:mod:`factors.lm`);
4. covariance (:mod:`factors.covariance`) and identifiability (:mod:`factors.identifiability`);
5. the typed result (:mod:`factors.result`).

Methods (``CalibrationOptions.method``): ``"robust"`` (default; per-component
Huber then Tukey, see :mod:`factors.robust`), ``"huber"`` (the original design:
GTSAM's Huber m-estimator on each 6-D factor, threshold on the whitened norm,
default ``sqrt(chi2.ppf(0.95, 6)) = 3.55``) and ``"least-squares"``.
Non-convergence, rank deficiency and implausible residuals are reported in the
result (``converged``, ``warnings``), never hidden; impossible input raises
:class:`kinematics.errors.InputError`.
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

from factors.base_frame import BaseFrameProblem
from factors.checks import check_identifiable_without_priors, check_input
from factors.covariance import joint_covariance
from factors.identifiability import WEAK_TOL, describe_direction, problem_identifiability
from factors.leg_factor import BatchEvaluator, build_graph
from factors.lm import LMOutcome, solve_lm
from factors.options import METHODS, CalibrationOptions
from factors.problem import CalibrationProblem, prior_sigmas_for
from factors.quality import assess
from factors.registration import Registration
from factors.result import CalibrationResult
from factors.robust import huber_weights, robust_weights
from factors.tracker_frame import GAUGE_DESCRIPTION, TrackerFrameProblem
from kinematics.errors import InputError
from kinematics.parameters import N_LEGS, ParameterLayout
from kinematics.session import Session

__all__ = ["METHODS", "CalibrationOptions", "CalibrationResult", "build_problem", "calibrate"]


def build_problem(session: Session, options: CalibrationOptions) -> CalibrationProblem:
    """The graph builder's problem for ``session`` (base or tracker frame) under ``options``."""
    layout = ParameterLayout(scale_factors=options.scale_factors)
    priors = prior_sigmas_for(layout, options)
    builder = TrackerFrameProblem if session.frame == "tracker" else BaseFrameProblem
    return builder(session, layout, priors)


def calibrate(session: Session, options: CalibrationOptions | None = None) -> CalibrationResult:
    """Estimate the parameters of ``session`` and their covariance.

    Minimises ``sum_n rho(M_n r_n(x)) + theta^T P theta / 2``: ``r_n`` (6,) the leg residuals of
    sample n (mm) whitened by the pose noise propagated into leg space (:mod:`kinematics.leg_noise`),
    ``rho`` the method's loss, ``P`` the priors (and the tracker frame's gauge), ``x`` the
    parameters (and, in the tracker frame, ``base_T_tracker`` and ``platform_T_target``).

    Args:
        session: N samples with nominal geometry and noise.
        options: method and solver options (defaults: robust, 10 mm priors).

    Returns:
        A :class:`CalibrationResult`; ``converged`` False and ``warnings`` when LM did not
        converge or the pose set does not identify the parameters.

    Raises:
        InputError: too few samples, unit or frame mistakes, rank deficiency with priors off.
    """
    options, clock = options or CalibrationOptions(), _Stopwatch()
    problem = build_problem(session, options)
    warnings = check_input(problem)
    check_identifiable_without_priors(problem)
    clock.lap("build")
    robust = robust_weights(problem, problem.initial_state(), options)
    warnings += robust.noise.warnings()
    clock.lap("robust_weights")
    graph, evaluator, lm = _solve(problem, robust, options)
    warnings += _convergence_warnings(lm, options)
    clock.lap("lm")
    e, weights = problem.whitened(lm.state), _final_weights(problem, lm, options)
    ident = problem_identifiability(problem, lm.state, weights)
    warnings += _identifiability_warnings(problem, ident)
    covariance, covariance_method = _covariance(graph, lm, evaluator, warnings)
    clock.lap("covariance")
    variance_factor, quality = _verdict(problem, options, e, weights, ident, lm, robust, warnings)
    return CalibrationResult(
        nominal=session.geometry,
        model=session.geometry.with_parameters(lm.state.theta),
        layout=problem.layout,
        theta=lm.state.theta,
        covariance=covariance[: problem.n_params, : problem.n_params],
        weights=weights,
        leg_residuals_mm=problem.evaluate(lm.state, want_jacobian=False).r,
        whitened_residuals=e,
        converged=lm.converged,
        iterations=lm.iterations,
        final_error=lm.final_error,
        variance_factor=variance_factor,
        identifiability=ident,
        warnings=warnings,
        options=options,
        timings_s=clock.total(),
        covariance_method=covariance_method,
        stage_iterations={**robust.iterations, "lm": lm.iterations},
        registration=_registration(problem, lm, covariance),
        noise=robust.noise,
        quality=quality,
        poses=problem.base_frame_poses(lm.state),
    )


def _covariance(graph, lm: LMOutcome, evaluator: BatchEvaluator, warnings: list[str]) -> tuple[np.ndarray, str]:
    """Stage 4: the joint covariance (a warning appended when it is unavailable)."""
    covariance, method = joint_covariance(graph, lm.values, evaluator)
    if not np.all(np.isfinite(covariance)):
        warnings.append("covariance unavailable: the information matrix is singular")
    return covariance, method


def _verdict(problem, options, e, weights, ident, lm, robust, warnings: list[str]):
    """The variance factor and the quality gate's verdict (residual warnings appended to ``warnings``)."""
    variance_factor = _variance_factor(problem, e, weights)
    warnings += _residual_warnings(variance_factor, weights)
    declared = options.priors is not None
    return variance_factor, assess(problem, options, weights, ident["rank"], lm.converged, robust.noise, declared)


def _solve(problem: CalibrationProblem, robust, options: CalibrationOptions):
    """Stage 3: the factor graph of the problem, and GTSAM LM on it from the robust stage's estimate."""
    evaluator = BatchEvaluator(problem, problem.preconditioners(problem.initial_state()))
    graph = build_graph(evaluator, _noise_model(options))
    return graph, evaluator, solve_lm(graph, evaluator, robust.state, robust.weights, options)


def _final_weights(problem: CalibrationProblem, lm: LMOutcome, options: CalibrationOptions) -> np.ndarray:
    """(N, 6) the component weights of the solution (``huber``: GTSAM's weight of each 6-D factor)."""
    if options.method != "huber":
        return lm.weights
    norms = np.linalg.norm(problem.whitened(lm.state), axis=1)
    return np.repeat(huber_weights(norms, options.effective_huber_k)[:, None], N_LEGS, axis=1)


class _Stopwatch:
    """Wall time per stage (s)."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = now - self.last
        self.last = now

    def total(self) -> dict[str, float]:
        return {**self.laps, "total": time.perf_counter() - self.start}


def _noise_model(options: CalibrationOptions) -> gtsam.noiseModel.Base | None:
    if options.method != "huber":
        return None
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(options.effective_huber_k), gtsam.noiseModel.Unit.Create(N_LEGS)
    )


def _convergence_warnings(lm: LMOutcome, options: CalibrationOptions) -> list[str]:
    if not (np.all(np.isfinite(lm.state.theta)) and np.isfinite(lm.final_error)):
        return ["LM produced non-finite values: the result is not usable"]
    if not lm.converged:
        return [f"LM did not converge within {options.max_iterations} iterations"]
    return []


def _identifiability_warnings(problem: CalibrationProblem, ident: dict) -> list[str]:
    n = problem.n_params
    if ident["rank"] < n:
        if problem.prior_sigmas is None:
            raise InputError("samples", f"the kept samples identify only {ident['rank']} of {n} parameter combinations")
        weakest = "; ".join(describe_direction(d) for d in ident["weak_directions"][:2])
        return [
            f"the pose set identifies only {ident['rank']} of {n} parameter combinations; the other "
            f"{n - ident['rank']} are set by the priors alone, and so is their covariance (weakest: {weakest})"
        ]
    if ident["singular_values"][-1] < WEAK_TOL:
        return [
            "weakly identified parameter combination (relative singular value "
            f"{ident['singular_values'][-1]:.1e}): {describe_direction(ident['weak_directions'][0])}"
        ]
    return []


def _variance_factor(problem: CalibrationProblem, e: np.ndarray, weights: np.ndarray) -> float:
    """``sum(e_kept^2) / (n_kept - free unknowns)``, about 1 when the noise model is right."""
    kept = weights > 0
    dof = int(kept.sum()) - (problem.n_unknowns - problem.n_gauge)
    return float(np.sum(e[kept] ** 2) / dof) if dof > 0 else float("nan")


def _residual_warnings(variance_factor: float, weights: np.ndarray) -> list[str]:
    warnings = []
    if np.isfinite(variance_factor) and variance_factor > 25.0:
        warnings.append(
            f"residuals are {np.sqrt(variance_factor):.1f} times the declared noise: the noise sigmas are too "
            "small, the data contain outliers (method 'robust' rejects them), or errors the model lacks "
            "(units, frame, compliance)"
        )
    kept = weights > 0
    rejected = int((~kept).sum())
    if rejected > 0.25 * kept.size:
        warnings.append(f"{rejected} of {kept.size} pose components were rejected as outliers")
    return warnings


def _registration(problem: CalibrationProblem, lm: LMOutcome, covariance: np.ndarray) -> Registration | None:
    if not problem.pose_keys:
        return None
    n = problem.n_params
    base_T_tracker, platform_T_target = (p.matrix() for p in lm.state.poses)
    return Registration(
        base_T_tracker=base_T_tracker,
        platform_T_target=platform_T_target,
        base_T_tracker_covariance=covariance[n : n + 6, n : n + 6],
        platform_T_target_covariance=covariance[n + 6 : n + 12, n + 6 : n + 12],
        gauge=GAUGE_DESCRIPTION,
        initial_base_T_tracker=problem.initial_state().poses[0].matrix(),
    )
