"""Calibrate a Session: the estimation pipeline.

``calibrate`` is the one public entry point. It runs named stages, each in its
own module, on a :class:`factors.problem.core.CalibrationProblem` that a graph
builder made from the session (:mod:`factors.problem.base_frame` or
:mod:`factors.problem.tracker_frame`):

1. input checks (:mod:`factors.solve.checks`);
2. robust weights (:mod:`factors.solve.robust`): which pose components to keep, and the noise;
3. GTSAM Levenberg-Marquardt on the kept set (:mod:`factors.solve.lm`): every solve after the IRLS
   (between the learned noise's rounds, and the final one);
4. covariance from LM's final linearisation (:mod:`factors.solve.covariance`) and identifiability
   (:mod:`factors.solve.identifiability`);
5. the typed result (:mod:`factors.result.document`).

Methods (``CalibrationOptions.method``): ``"robust"`` (default; per-component
Huber then Tukey, see :mod:`factors.solve.robust`), ``"huber"`` (the original design:
GTSAM's Huber m-estimator on each 6-D factor, threshold on the whitened norm,
default ``sqrt(chi2.ppf(0.95, 6)) = 3.55``) and ``"least-squares"``.
Non-convergence, rank deficiency and implausible residuals are reported in the
result (``converged``, ``warnings``), never hidden; impossible input raises
:class:`kinematics.errors.InputError`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from datetime import UTC, datetime

import gtsam
import numpy as np

from factors.accuracy.adequacy import assess_accuracy
from factors.accuracy.block import Accuracy
from factors.options import METHODS, CalibrationOptions
from factors.problem.build import build_problem
from factors.problem.core import CalibrationProblem
from factors.problem.linearized import CalibrationFit
from factors.problem.tracker_frame import GAUGE_DESCRIPTION
from factors.result.document import CalibrationResult
from factors.result.registration import Registration
from factors.solve.checks import check_identifiable_without_priors, check_input
from factors.solve.covariance import CHOLESKY, joint_covariance
from factors.solve.identifiability import describe_direction, problem_identifiability
from factors.solve.leg_factor import BatchEvaluator
from factors.solve.lm import LMOutcome, LMPolish, verdict_weights
from factors.solve.quality import Evidence, assess
from factors.solve.robust import robust_weights
from factors.terms.fit import ConditionsFit, LegTermsFit, check_terms, term_tests
from factors.terms.smoothness import shaped_stroke
from factors.thresholds import WEAK_TOL
from kinematics.campaign import combine_sessions, session_slices
from kinematics.conditions import MODEL_TERMS, TERMS, conditions_to_dict
from kinematics.errors import InputError
from kinematics.parameters import LEG_TERMS, N_LEGS
from kinematics.rotations import poses_rad_to_deg
from kinematics.session import Session
from kinematics.transforms import matrix_pose

UNCHECKED = "accuracy checks unavailable: the information matrix is singular"

__all__ = ["METHODS", "CalibrationOptions", "CalibrationResult", "build_problem", "calibrate"]


def calibrate(session: Session | Sequence[Session], options: CalibrationOptions | None = None) -> CalibrationResult:
    """Estimate the parameters of ``session`` (or of several sessions together) and their covariance.

    Minimises ``sum_n rho(M_n r_n(x)) + theta^T P theta / 2``: ``r_n`` (6,) the leg residuals of
    sample n (mm) whitened by the pose noise propagated into leg space (:mod:`kinematics.leg_noise`),
    ``rho`` the method's loss, ``P`` the priors (and the tracker frame's gauge), ``x`` the
    parameters (and, in the tracker frame, ``base_T_tracker`` and ``platform_T_target``).

    With ``options.terms`` the condition terms (:mod:`kinematics.conditions`) are estimated
    with the parameters, and each is tested (:mod:`factors.terms.fit`).

    Args:
        session: N samples with nominal geometry and noise; or several sessions of one actuator,
            which share the parameters (tracker frame: each its own ``base_T_tracker``).
        options: method and solver options (defaults: robust, 10 mm priors, no condition terms).

    Returns:
        A :class:`CalibrationResult`; ``converged`` False and ``warnings`` when LM did not
        converge or the pose set does not identify the parameters.

    Raises:
        InputError: too few samples, unit or frame mistakes, rank deficiency with priors off.
    """
    options = options or CalibrationOptions()
    if options.terms == "auto":
        from factors.terms.selection import choose_terms

        return choose_terms(session, options, calibrate)
    term_warnings = [] if isinstance(session, Session) else _noise_declarations(session)
    session = session if isinstance(session, Session) else combine_sessions(session)
    term_warnings += check_terms(session, options.requested_terms)
    result, fit = shaped_stroke(_calibrate, session, options, options.requested_terms, term_warnings)
    if not result.term_tests:
        return with_accuracy(result, fit)
    unsupported = [t for t in result.term_tests if not t.supported]
    if unsupported and options.drop_unsupported_terms:
        kept = [t.term for t in result.term_tests if t.supported]
        refit, fit = shaped_stroke(_calibrate, session, options, kept, term_warnings)
        result = select_terms(result, refit)
    for t in unsupported:
        result.warnings.append(
            f"the data do not support the {t.term} term (likelihood ratio {t.lr_statistic:.3g} on "
            f"{t.n_parameters} parameters, p = {t.p_value:.2g}): "
            + ("dropped from the model" if options.drop_unsupported_terms else "consider calibrating without it")
        )
    if unsupported and session.frame == "tracker" and session.n_sessions > 1 and not options.share_base_T_tracker:
        result.warnings.append(
            "with a base_T_tracker per session, a per-leg length change is nearly a rigid motion of the tracker, "
            "so each session's registration absorbs most of the condition terms: if the tracker stayed in place, "
            "calibrate with share_base_T_tracker"
        )
    return with_accuracy(result, fit)


def with_accuracy(result: CalibrationResult, fit: CalibrationFit) -> CalibrationResult:
    """``result`` with its accuracy block (:mod:`factors.accuracy.adequacy`), the block's warnings, and the
    quality gate's verdict on an inadequate model: a reason when the widened prediction exceeds
    ``required_accuracy_mm``."""
    start = time.perf_counter()
    try:
        accuracy = assess_accuracy(result, fit)
    except np.linalg.LinAlgError:
        accuracy = Accuracy.unchecked(UNCHECKED)
    warnings, quality = list(result.warnings), result.quality
    predicted, required = accuracy.predicted_position_mm, result.options.required_accuracy_mm
    if accuracy.model_adequate is False:
        found = "; ".join(r for r in accuracy.reasons if not r.startswith("not "))  # the effects, not the limits
        if required is not None and predicted is not None and predicted > required:
            reason = (
                f"the adequacy checks found an effect the model lacks ({found}) and the predicted accuracy "
                f"{predicted:.3g} mm exceeds the required {required:g} mm"
            )
            quality = replace(quality, reasons=(*quality.reasons, reason), usable=quality.usable and not quality.gate)
        else:
            warnings.append(
                f"the adequacy checks found an effect the model lacks: {found}; the predicted accuracy is widened "
                f"to {predicted:.3g} mm (the covariance alone: {accuracy.covariance_position_mm:.3g} mm)"
                if predicted is not None and accuracy.covariance_position_mm is not None
                else f"the adequacy checks found an effect the model lacks: {found}"
            )
    warnings += [r for r in accuracy.reasons if r.startswith("not cross-validated") and "redundancy" in r]
    if accuracy.repeatability is not None:  # the machine's share (trusted spec), or what it would be
        warnings.append(accuracy.repeatability["statement"])
    accuracy = accuracy.against(required)
    if accuracy.requirement is not None and accuracy.requirement["meets"] is not True:
        warnings.append(f"the calibration {accuracy.requirement['statement']}")
    timings = {**result.timings_s, "accuracy": time.perf_counter() - start}
    timings["total"] = result.timings_s.get("total", 0.0) + timings["accuracy"]
    calibrated_at = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")  # the Result's own time, not its report's
    return replace(
        result, accuracy=accuracy, warnings=warnings, quality=quality, timings_s=timings, calibrated_at=calibrated_at
    )


def _noise_declarations(sessions: Sequence[Session]) -> list[str]:
    """A warning when combined sessions declare different noise (one noise model serves them all)."""
    declared = [s.noise for s in sessions]
    if all(n == declared[0] for n in declared):
        return []
    k = next(k for k, n in enumerate(declared) if n != declared[0])
    return [
        f"sessions[{k}] declares other noise than sessions[0] ({declared[k].to_dict()} against "
        f"{declared[0].to_dict()}): one noise model serves all sessions, sessions[0]'s as declared, learned "
        "from the data per group unless estimate_noise is off"
    ]


def _calibrate(
    session: Session,
    options: CalibrationOptions,
    terms: Sequence[str],
    term_warnings: list[str],
    tests: dict | None = None,
) -> tuple[CalibrationResult, CalibrationFit]:
    """The pipeline on one (combined) session with the terms ``terms``: the result, and its fit for the accuracy
    checks; ``tests["blocks"]`` keeps the term tests for a later call (factors.terms.smoothness.shaped_stroke)."""
    clock = _Stopwatch()
    problem = build_problem(session, options, terms)
    warnings = check_input(problem) + term_warnings
    check_identifiable_without_priors(problem)
    clock.lap("build")
    robust, polish, lm = _robust_and_lm(problem, options, clock, warnings)
    evaluator = polish.evaluator
    e, weights = problem.whitened(lm.state), verdict_weights(problem, lm.state, lm.weights, options)
    fit = CalibrationFit(problem, lm.state, weights)
    ident = problem_identifiability(problem, lm.state, weights)
    warnings += _identifiability_warnings(problem, ident)
    covariance, covariance_method = _covariance(lm, evaluator, warnings)
    evaluator.release()
    clock.lap("covariance")
    variance_factor, dof = fit.variance_factor(e)
    evidence = Evidence(
        weights, ident["rank"], lm.termination, robust.noise, options.priors is not None, variance_factor, dof
    )
    quality, gate_warnings = assess(problem, options, evidence)
    tests = {} if tests is None else tests
    blocks = tests.get("blocks") or tests.setdefault("blocks", _term_blocks(problem, lm.state, weights, options))
    conditions, leg_terms, test_warnings = blocks
    result = CalibrationResult(
        nominal=session.geometry,
        model=session.geometry.with_parameters(problem.layout.static_part(lm.state.theta)),
        layout=problem.layout,
        theta=lm.state.theta,
        covariance=covariance[: problem.n_params, : problem.n_params],
        weights=weights,
        leg_residuals_mm=problem.evaluate(lm.state, want_jacobian=False).r,
        whitened_residuals=e,
        converged=lm.converged,
        iterations=polish.iterations,
        final_error=lm.final_error,
        variance_factor=variance_factor,
        identifiability=ident,
        warnings=warnings + gate_warnings + test_warnings,
        options=options,
        timings_s=clock.total(),
        covariance_method=covariance_method,
        stage_iterations={**robust.iterations, "lm": polish.iterations},
        registration=_registration(problem, lm, covariance),
        noise=robust.noise,
        quality=quality,
        poses=problem.base_frame_poses(lm.state),
        conditions=conditions,
        leg_terms=leg_terms,
        sessions=_sessions(problem, lm.state),
        terminations={**robust.terminations, "lm": lm.termination},
    )
    return result, fit


def _robust_and_lm(problem: CalibrationProblem, options: CalibrationOptions, clock: _Stopwatch, warnings: list[str]):
    """Stages 2 and 3: the robust weights (LM solving between the noise rounds) and the final LM solve; their
    warnings appended. (robust outcome, the LMPolish with its graph, the final LMOutcome)."""
    polish = LMPolish(problem, options, _noise_model(options))
    robust = robust_weights(problem, problem.initial_state(), options, polish)
    warnings += robust.noise.warnings() + robust.warnings()
    warnings += [f"an LM solve between two noise rounds did not converge: {m}" for m in polish.unconverged]
    clock.lap("robust_weights")
    rounds_seconds = polish.seconds
    lm = polish.solve(robust.state, robust.weights)
    if not lm.converged:
        warnings.append(f"the LM stage did not converge: {lm.termination.message}")
    clock.lap("lm")
    clock.shift(rounds_seconds, "robust_weights", "lm")  # LM's solves between the noise rounds count as LM's
    return robust, polish, lm


def _term_blocks(problem: CalibrationProblem, state, weights, options):
    """The conditions block (reference, data range and the test of each condition term) and the leg terms'
    block, each None without such terms, and the tests' warnings."""
    if not problem.layout.model_terms:
        return None, None, []
    tests, warnings = term_tests(problem, state, weights, options.term_test_level)
    requested = options.requested_terms
    conditions = None
    if problem.layout.terms:
        condition_tests = [t for t in tests if t.term in TERMS]
        requested_conditions = tuple(t for t in requested if t in TERMS)
        conditions = ConditionsFit.of(problem.session, problem.reference, condition_tests, requested_conditions)
    leg_tests = tuple(t for t in tests if t.term in LEG_TERMS)
    leg_terms = None
    if leg_tests:
        requested_legs = tuple(t for t in requested if t in LEG_TERMS)
        layout = problem.layout
        leg_terms = LegTermsFit(
            terms=tuple(t.term for t in leg_tests),
            tests=leg_tests,
            requested=requested_legs,
            pitch_lead_mm=layout.pitch_lead_mm,
            stroke_range_mm=layout.stroke_mm,
        )
    return conditions, leg_terms, warnings


def select_terms(full: CalibrationResult, refit: CalibrationResult) -> CalibrationResult:
    """``refit`` (the model with the supported terms only) carrying the tests of the terms ``full`` dropped."""
    blocks = {}
    for name in ("conditions", "leg_terms"):
        block, kept_block = getattr(full, name), getattr(refit, name)
        if block is None:
            continue
        kept = kept_block.tests if kept_block is not None else ()
        dropped = tuple(t for t in block.tests if t.term not in {k.term for k in kept})
        blocks[name] = replace(
            block,
            terms=tuple(t.term for t in kept),
            tests=tuple(sorted((*kept, *dropped), key=lambda t: MODEL_TERMS.index(t.term))),
            dropped=tuple(t.term for t in dropped),
        )
    timings = {**refit.timings_s, "total": refit.timings_s["total"] + full.timings_s["total"]}
    return replace(refit, **blocks, timings_s=timings)


def _sessions(problem: CalibrationProblem, state) -> list[dict] | None:
    """Per combined session: samples, mean conditions and (tracker frame) its base_T_tracker; None for one."""
    session = problem.session
    if session.n_sessions == 1:
        return None
    out = []
    frames = [state.poses[0], *state.poses[2:]] if problem.pose_keys else []
    frames = frames * session.n_sessions if len(frames) == 1 else frames  # one shared base_T_tracker
    for k, rows in enumerate(session_slices(session)):
        entry: dict = {"index": k, "n_samples": int(rows.size)}
        if session.conditions is not None:
            entry["conditions"] = conditions_to_dict(session.conditions[rows].mean(axis=0))
        if frames:
            entry["base_T_tracker"] = poses_rad_to_deg(matrix_pose(frames[k].matrix())).tolist()
        out.append(entry)
    return out


def _covariance(lm: LMOutcome, evaluator: BatchEvaluator, warnings: list[str]) -> tuple[np.ndarray, str]:
    """Stage 4: the joint covariance from LM's final linearisation (a warning appended when it is unavailable or
    came from the eigendecomposition)."""
    covariance, method = joint_covariance(lm.linear, evaluator)
    if not np.all(np.isfinite(covariance)):
        warnings.append("covariance unavailable: the information matrix is singular (stored as null)")
    elif not method.startswith(CHOLESKY):
        warnings.append(
            f"covariance by the fallback ({method}): the Cholesky factorisation of the information failed; "
            "check the identifiability block for the weakest combinations"
        )
    return covariance, method


class _Stopwatch:
    """Wall time per stage (s)."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = now - self.last
        self.last = now

    def shift(self, seconds: float, source: str, target: str) -> None:
        """Count ``seconds`` of stage ``source`` as stage ``target``'s."""
        self.laps[source] -= seconds
        self.laps[target] += seconds

    def total(self) -> dict[str, float]:
        return {**self.laps, "total": time.perf_counter() - self.start}


def _noise_model(options: CalibrationOptions) -> gtsam.noiseModel.Base | None:
    if options.method != "huber":
        return None
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(options.effective_huber_k), gtsam.noiseModel.Unit.Create(N_LEGS)
    )


def _identifiability_warnings(problem: CalibrationProblem, ident: dict) -> list[str]:
    n = problem.n_params
    if ident["rank"] < n:
        if problem.tolerance_priors_off:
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


def _registration(problem: CalibrationProblem, lm: LMOutcome, covariance: np.ndarray) -> Registration | None:
    if not problem.pose_keys:
        return None
    n = problem.n_params
    base_T_tracker, platform_T_target = (p.matrix() for p in lm.state.poses[:2])
    return Registration(
        base_T_tracker=base_T_tracker,
        platform_T_target=platform_T_target,
        base_T_tracker_covariance=covariance[n : n + 6, n : n + 6],
        platform_T_target_covariance=covariance[n + 6 : n + 12, n + 6 : n + 12],
        gauge=GAUGE_DESCRIPTION,
        initial_base_T_tracker=problem.initial_state().poses[0].matrix(),
    )
