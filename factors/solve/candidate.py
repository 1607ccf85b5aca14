"""One candidate term set of ``terms: "auto"`` fitted for scoring (:mod:`factors.terms.selection`).

The selection needs of each candidate only what it is scored and guarded by: the solution, the kept set and the
learned noise (for its cross-validation) and the likelihood-ratio test of each term. This fit runs the
pipeline's input checks and robust stage, warm from a solved nested candidate when one is given
(:class:`factors.solve.robust.WarmStart`: the Huber and Tukey IRLS skipped), and the final solve by the numpy
kernel, which lands where GTSAM's LM lands at the same weights (to 1e-9 relative,
``tests/factors/solve/test_gtsam_final_solve.py``) at a fraction of its cost for a fit that is not reported;
no covariance, identifiability or accuracy block. The chosen set is then calibrated by the whole pipeline.
"""

from __future__ import annotations

from collections.abc import Sequence

from factors.options import CalibrationOptions
from factors.problem.build import build_problem
from factors.problem.linearized import CalibrationFit
from factors.solve.checks import check_identifiable_without_priors, check_input
from factors.solve.gauss_newton import Loss, solve
from factors.solve.robust import WarmStart, robust_weights
from factors.terms.fit import TermTest, term_tests
from kinematics.session import Session

SCALE = "scale"  # a candidate's pseudo-term: the per-leg scale errors ds{i} (option scale_factors)


def fit_candidate(
    session: Session, options: CalibrationOptions, terms: Sequence[str], nested: CalibrationFit | None = None
) -> tuple[CalibrationFit, list[TermTest]]:
    """Fit the terms ``terms`` (all kept; :data:`SCALE` among them: with the scale errors) to a combined
    ``session`` under ``options`` (module docstring), warm from ``nested`` (a solved candidate with a subset of
    ``terms``) if given.

    Returns:
        The fit (problem with its final noise, solution, (N, 6) weights) and the test of each term.

    Raises:
        InputError: as :func:`factors.solve.pipeline.calibrate` for input the candidate cannot be fitted to.
    """
    scaled = SCALE in terms  # the scale errors as a candidate: the 48-parameter model, tested like a term
    terms = [t for t in terms if t != SCALE]
    update = {"terms": terms, "drop_unsupported_terms": False, **({"scale_factors": True} if scaled else {})}
    options = options.model_copy(update=update)
    problem = build_problem(session, options, terms)
    check_input(problem)
    check_identifiable_without_priors(problem)
    warm = None
    if nested is not None:
        start = problem.state_from(nested.problem.layout, nested.state)
        warm = WarmStart(start, nested.problem.noise if options.estimate_noise else None)
    robust = robust_weights(problem, problem.initial_state(), options, None, warm)
    if options.method == "robust":  # the kept set, decided again at the solution until it settles
        out = solve(problem, robust.state, Loss("fixed", weights=robust.weights), kept_set_c=options.tukey_c)
    elif options.method == "huber":  # GTSAM's robust factor: Huber on each sample's whitened 6-D norm
        out = solve(problem, robust.state, Loss("huber-norm", options.effective_huber_k))
    else:
        out = solve(problem, robust.state, Loss("fixed", weights=robust.weights))
    fit = CalibrationFit(problem, out.state, out.weights)
    tested = (*problem.layout.model_terms, SCALE) if scaled else None
    tests, _ = term_tests(problem, out.state, out.weights, options.term_test_level, tested)
    return fit, tests
