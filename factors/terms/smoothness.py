"""The stroke spline's priors, chosen by the data: the evidence for the spline part beyond the quadratic.

The stroke term (:mod:`kinematics.leg_terms`) is a quadratic in ``u`` (the command over the stroke, -1..1) whose
``u^2`` coefficient may change at three knots (a quadratic spline, in its mixed-model form). The changes are
held in orthonormal coordinates: their common part ``sa`` (an S-curve like ``u^3``: one shape the data fix well)
with the prior ``N(0, tau^2)`` (``priors.stroke_bend_mm``), and their two differences ``sb``, ``sc`` with
``N(0, sigma^2)`` (``priors.stroke_smoothness_mm``, the smoothness prior). A single prior on the three changes
would lend the differences, which the data hardly see, the size of the common part and make the prediction
pessimistic (measured 3x on the large-stroke preset).

Undeclared, ``tau`` and ``sigma`` are those the data make most probable (type-II maximum likelihood). At the
quadratic's solution, with ``z`` the score of the 18 spline coefficients, ``S`` their information once the other
unknowns are profiled out (Schur complement, whitened units over the variance factor) and ``D`` the priors'
variances, the log evidence beyond the quadratic is, to the linearisation's accuracy,

    ``log E = 1/2 z^T (S + D^-1)^-1 z - 1/2 log det(I + D S)``,

maximised over a log grid of each (:data:`factors.thresholds.STROKE_SMOOTHNESS_RANGE_MM`; its lower end holds a
part at zero). The spline part is kept when ``E`` exceeds :data:`factors.thresholds.STROKE_SPLINE_BAYES_FACTOR`
(strong evidence), else the stroke term stays the quadratic. The calibration is then solved again with those
priors (:func:`shaped_stroke`), and the answer says which it used and why.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from factors.options import CalibrationOptions, PriorSigmas
from factors.problem.linearized import CalibrationFit
from factors.problem.normal_equations import dense_jacobian
from factors.result.schema import StrokeSmoothnessPublic
from factors.thresholds import STROKE_SMOOTHNESS_GRID, STROKE_SMOOTHNESS_RANGE_MM, STROKE_SPLINE_BAYES_FACTOR
from kinematics.leg_terms import stroke_knot_basis, stroke_position


@dataclass(frozen=True, kw_only=True)
class StrokeSmoothness:
    """The stroke spline's priors, and who set them.

    Attributes:
        bend_mm: the common change's prior 1-sigma ``tau`` (mm); 0 when the stroke term is the quadratic.
        sigma_mm: the differences' prior 1-sigma ``sigma`` (mm), the smoothness prior; 0 with the quadratic.
        declared: the options declared both (else the data chose what they left unset).
        log_evidence: the chosen priors' log evidence beyond the quadratic (nats; None when declared).
    """

    bend_mm: float
    sigma_mm: float
    declared: bool
    log_evidence: float | None = None

    def to_dict(self) -> dict:
        """JSON form (the ``leg_terms`` block's ``stroke_smoothness``)."""
        return {
            "bend_mm": self.bend_mm,
            "sigma_mm": self.sigma_mm,
            "declared": self.declared,
            "log_evidence": self.log_evidence,
        }

    @classmethod
    def from_block(cls, block: StrokeSmoothnessPublic) -> StrokeSmoothness:
        """Read a validated ``stroke_smoothness`` block (:class:`factors.result.schema.StrokeSmoothnessPublic`)."""
        return cls(
            bend_mm=block.bend_mm, sigma_mm=block.sigma_mm, declared=block.declared, log_evidence=block.log_evidence
        )

    @property
    def spline(self) -> bool:
        """Whether the stroke term carries its spline part."""
        return self.bend_mm > 0

    @property
    def sentence(self) -> str:
        """What the answer says about the stroke term's shape."""
        priors = f"S-curve prior {self.bend_mm:.3g} mm, smoothness prior {self.sigma_mm:.3g} mm"
        if self.declared:
            return f"the stroke term is a quadratic spline with the declared priors ({priors})"
        if not self.spline and self.log_evidence is None:
            return "the stroke term is a quadratic: the information is singular, so the spline's evidence is unread"
        if not self.spline:
            return "the stroke term is a quadratic: the data give no strong evidence for bends at the spline's knots"
        evidence = f"log evidence {self.log_evidence:.3g}"
        return f"the stroke term is a quadratic spline, its {priors} chosen by the data ({evidence})"


def declared_priors(options: CalibrationOptions) -> tuple[float | None, float | None]:
    """The options' (``priors.stroke_bend_mm``, ``priors.stroke_smoothness_mm``) (mm), None where unset."""
    priors = options.priors
    return (None, None) if priors is None else (priors.stroke_bend_mm, priors.stroke_smoothness_mm)


def with_priors(options: CalibrationOptions, bend_mm: float, sigma_mm: float) -> CalibrationOptions:
    """``options`` declaring the stroke spline's priors (mm, > 0): what its solve takes."""
    priors = (options.priors or PriorSigmas()).model_copy(
        update={"stroke_bend_mm": bend_mm, "stroke_smoothness_mm": sigma_mm}
    )
    return options.model_copy(update={"priors": priors})


def choose_priors(fit: CalibrationFit, variance_factor: float, declared=(None, None)) -> StrokeSmoothness:
    """The stroke spline's priors the data make most probable (module docstring) at ``fit``, a solved calibration
    whose stroke term is the quadratic (``variance_factor``: its whitened residuals' scale); a ``declared`` (tau,
    sigma) part is held at its value."""
    grid = np.geomspace(*STROKE_SMOOTHNESS_RANGE_MM, STROKE_SMOOTHNESS_GRID)
    taus, sigmas = (grid if d is None else np.array([d]) for d in declared)
    pairs = np.array([(t, s) for t in taus for s in sigmas])
    try:
        score, information = spline_score(fit, variance_factor)
    except np.linalg.LinAlgError:  # a singular information: no evidence can be read, the quadratic stays
        return StrokeSmoothness(bend_mm=0.0, sigma_mm=0.0, declared=False, log_evidence=None)
    per_leg = np.stack([pairs[:, 0], pairs[:, 1], pairs[:, 1]], axis=1)  # sa, sb, sc
    evidence = log_evidence(score, information, np.tile(per_leg, (1, score.size // 3)))
    best = int(np.argmax(evidence))
    if evidence[best] <= np.log(STROKE_SPLINE_BAYES_FACTOR):
        return StrokeSmoothness(bend_mm=0.0, sigma_mm=0.0, declared=False, log_evidence=float(evidence[best]))
    tau, sigma = pairs[best]
    return StrokeSmoothness(
        bend_mm=float(tau), sigma_mm=float(sigma), declared=False, log_evidence=float(evidence[best])
    )


def spline_score(fit: CalibrationFit, variance_factor: float) -> tuple[np.ndarray, np.ndarray]:
    """((18,) score ``z``, (18, 18) profiled information ``S``) of the spline coefficients (leg-major, three per
    leg) at ``fit``'s solution, in whitened units divided by the variance factor (module docstring)."""
    lin = fit.linearize(variance_factor)
    problem = fit.problem
    u = stroke_position(problem.layout, problem.session.leg_lengths)
    G = stroke_knot_basis(u) / np.asarray(problem.nominal.length_scales, dtype=float)[:, None]
    A_knots = dense_jacobian(problem.W, G, None)  # (N, 6, 18): d whitened residual / d w, like the sq column's
    weighted = A_knots * lin.w[..., None]
    C = np.einsum("nra,nrb->ab", weighted, A_knots)
    B = np.einsum("nra,nrb->ab", lin.A * lin.w[..., None], A_knots)
    z = np.einsum("nra,nr->a", weighted, lin.e)  # the other unknowns' gradient is zero at the solution
    S = C - B.T @ np.linalg.solve(lin.H, B)
    return z / np.sqrt(lin.s2), 0.5 * (S + S.T) / lin.s2


def log_evidence(score: np.ndarray, information: np.ndarray, prior_sigmas: np.ndarray) -> np.ndarray:
    """(K,) ``log E`` (module docstring) of the (m,) ``score`` and (m, m) ``information`` for each of K sets of
    the coefficients' prior 1-sigmas ``prior_sigmas`` (K, m) mm."""
    d = np.asarray(prior_sigmas, dtype=float)
    M = np.eye(score.size) + d[:, :, None] * information[None] * d[:, None, :]  # I + D^1/2 S D^1/2
    L = np.linalg.cholesky(M)
    y = np.linalg.solve(L, (d * score)[:, :, None])[:, :, 0]
    return 0.5 * np.sum(y**2, axis=1) - np.sum(np.log(np.diagonal(L, axis1=1, axis2=2)), axis=1)


def smoothness_for(options: CalibrationOptions, fit: CalibrationFit, variance_factor: float) -> StrokeSmoothness:
    """The stroke spline's priors for a solved ``fit`` under ``options``: as declared when both are, else as the
    evidence at ``fit`` (its stroke term the quadratic; ``variance_factor`` its) chooses them."""
    declared = declared_priors(options)
    if None not in declared:
        return StrokeSmoothness(bend_mm=declared[0], sigma_mm=declared[1], declared=True)
    return choose_priors(fit, variance_factor, declared)


def shaped_stroke(calibrate_once, session, options: CalibrationOptions, terms, term_warnings: list[str]):
    """``calibrate_once(session, options, terms, term_warnings, tests)`` (the pipeline's one solve: a
    (CalibrationResult, CalibrationFit)) with its stroke term's spline priors declared or chosen
    (:func:`smoothness_for`): unless both are declared, the quadratic is solved first and, when the evidence asks
    for bends, the spline after it with the chosen priors, keeping the quadratic's term tests (the stroke term's
    test is the quadratic's)."""
    tests: dict = {}
    result, fit = calibrate_once(session, options, terms, term_warnings, tests)
    if result.leg_terms is None or not result.layout.stroke:
        return result, fit
    smooth = smoothness_for(options, fit, result.variance_factor)
    if not smooth.declared and smooth.spline:
        first = result.timings_s["total"]
        spline = with_priors(options, smooth.bend_mm, smooth.sigma_mm)
        result, fit = calibrate_once(session, spline, terms, term_warnings, tests)
        result = replace(result, timings_s={**result.timings_s, "total": result.timings_s["total"] + first})
    return replace(result, leg_terms=replace(result.leg_terms, stroke_smoothness=smooth)), fit


def shaped_candidate(fit_once, session, options: CalibrationOptions, terms, fit: CalibrationFit) -> CalibrationFit:
    """A ``--terms auto`` candidate's ``fit`` with the stroke term (:func:`factors.solve.candidate.fit_candidate`
    ``fit_once``) refitted with the spline part the evidence chose (:func:`smoothness_for`), warm from the
    quadratic's (itself when the priors are declared or the quadratic is kept): the cross-validation then scores
    the stroke term the calibration would use."""
    if "stroke" not in terms:
        return fit
    smooth = smoothness_for(options, fit, fit.variance_factor()[0])
    if smooth.declared or not smooth.spline:
        return fit
    return fit_once(session, with_priors(options, smooth.bend_mm, smooth.sigma_mm), terms, fit)[0]
