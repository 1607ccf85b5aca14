"""The stroke term's spline part and its smoothness chosen by the data (factors.terms.smoothness,
kinematics.leg_terms): the evidence formula against a direct Gaussian marginal likelihood, the Jacobians, the
choice on a cubic and on a quadratic stroke error, the document and the commands.

Truths: the paper's control machine (the stroke: the legs the session commands) or the large-stroke preset's (legs
650-920 mm, a declared stroke), one session of 50 poses at (45 deg, 10 C), mid noise, whose legs carry a stroke
error of 0.15 mm at the ends of the stroke: ``u^3`` (no quadratic describes it) or ``u^2``; 200 held-out targets
commanded in their order on the same machine.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.services import use_cases
from factors.options import CalibrationOptions, PriorSigmas
from factors.result.document import CalibrationResult
from factors.solve.pipeline import build_problem, calibrate
from factors.terms.smoothness import log_evidence
from kinematics.inverse import leg_lengths_at
from kinematics.leg_terms import STROKE_KNOT_COORDINATES, STROKE_KNOTS, LegCorrection, stroke_knot_basis
from kinematics.metrics import pose_errors
from kinematics.rotations import poses_rad_to_deg
from kinematics.simulate_leg_errors import ActuatorError, stroke_range, with_leg_error
from tests.factors.solve.test_leg_factor import assert_factor_matches_numerical_derivative
from tests.factors.terms.test_backlash_term import mismatch_campaign
from tests.factors.terms.test_condition_terms import assert_leg_jacobian_matches_central_differences

SIZE_MM = 0.15
STROKE = CalibrationOptions(terms=["stroke"])
# a smoothness prior far below the data's resolution: the quadratic, as the stroke term was before its spline part
QUADRATIC = CalibrationOptions(terms=["stroke"], priors=PriorSigmas(stroke_bend_mm=1e-6, stroke_smoothness_mm=1e-6))


def _machine(kind: str, seed: int, preset: str = "paper"):
    """(campaign, session with the stroke error ``kind``)."""
    c = mismatch_campaign("control", seed, preset=preset)
    return c, with_leg_error(c.sessions[0], kind, SIZE_MM)


def _held_out_mm(c, kind: str, result: CalibrationResult) -> float:
    """Mean position error (mm) of the held-out targets commanded by ``result`` on the machine with ``kind``."""
    condition, targets = c.held_out_conditions[0], c.held_out_poses[0]
    at = np.tile(condition, (targets.shape[0], 1))
    commands = leg_lengths_at(result.model, targets, result.condition_terms, at)
    commands = result.leg_correction().commands(commands, result.model.length_scales)
    stroke = stroke_range(result.nominal, c.sessions[0].leg_lengths)
    e = ActuatorError(kind=kind, size=SIZE_MM).error(commands, result.nominal, stroke)
    return float(pose_errors(c.truth.reached(commands + e, at, targets, 1), targets)[0].mean())


@pytest.fixture(scope="module")
def fitted():
    """Per stroke error (and the cubic on the large-stroke preset), two seeded machines calibrated with the
    chosen priors and with the quadratic."""
    out = {}
    for name, kind, preset in (("stroke-cubic", "stroke-cubic", "paper"), ("stroke", "stroke", "large-stroke"),
                               ("large-stroke cubic", "stroke-cubic", "large-stroke")):  # fmt: skip
        out[name] = []
        for seed in range(2):
            c, session = _machine(kind, seed, preset)
            out[name].append((c, calibrate(session, STROKE), calibrate(session, QUADRATIC)))
    return out


def test_log_evidence_is_the_gaussian_marginal_likelihood_ratio(rng):
    """On a linear model y = X b + A w + e (b flat, w ~ N(0, diag(d^2)), e ~ N(0, 1)), log E(d) is
    log N(y; 0, I + A D A^T) - log N(y; 0, I) with b profiled out: computed here by projecting X out."""
    n, p, m = 40, 5, 6
    X, A = rng.normal(size=(n, p)), rng.normal(size=(n, m))
    y = X @ rng.normal(size=p) + A @ rng.normal(scale=0.3, size=m) + rng.normal(size=n)
    Q = np.linalg.qr(X, mode="complete")[0][:, p:]  # the complement of X: b's flat prior integrates it out
    Ay, yy = Q.T @ A, Q.T @ y
    H = X.T @ X
    score = A.T @ (y - X @ np.linalg.solve(H, X.T @ y))
    information = A.T @ A - A.T @ X @ np.linalg.solve(H, X.T @ A)
    sigmas = np.array([np.full(m, 0.01), np.full(m, 0.3), [3.0, 1.0, 0.1, 1e-4, 0.5, 2.0]])
    direct = []
    for d in sigmas:
        cov = np.eye(n - p) + Ay @ np.diag(d**2) @ Ay.T
        logdet = np.linalg.slogdet(cov)[1]
        direct.append(-0.5 * (yy @ np.linalg.solve(cov, yy) + logdet) + 0.5 * yy @ yy)
    np.testing.assert_allclose(log_evidence(score, information, sigmas), direct, rtol=1e-9, atol=1e-9)


def test_knot_basis_is_the_truncated_squares_in_orthonormal_coordinates():
    u = np.array([-1.0, -0.5, -0.25, 0.0, 0.3, 1.0])
    truncated = np.stack([np.maximum(u - k, 0.0) ** 2 for k in STROKE_KNOTS], axis=-1)
    np.testing.assert_allclose(stroke_knot_basis(u), truncated @ STROKE_KNOT_COORDINATES, atol=1e-15)
    np.testing.assert_allclose(STROKE_KNOT_COORDINATES.T @ STROKE_KNOT_COORDINATES, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(STROKE_KNOT_COORDINATES[:, 0], 1 / np.sqrt(3))  # sa: equal changes at every knot


@pytest.mark.parametrize("scale_factors", [False, True])
def test_leg_jacobian_with_the_spline_matches_central_differences(rng, scale_factors):
    _, session = _machine("stroke-cubic", 0)
    options = QUADRATIC.model_copy(update={"scale_factors": scale_factors})
    problem = build_problem(session, options)
    assert problem.layout.stroke_knots and problem.leg_basis.shape[-1] == (1 if scale_factors else 2) + 3
    assert problem.layout.names[: problem.layout.per_leg][-3:] == ("sa1", "sb1", "sc1")
    theta = rng.uniform(-0.5, 0.5, problem.n_params)
    assert_leg_jacobian_matches_central_differences(problem, theta)
    for sample in (0, 11):
        assert_factor_matches_numerical_derivative(problem, theta, sample)


def test_a_cubic_stroke_error_gets_a_spline_that_cuts_the_held_out_error(fitted):
    """The evidence asks for the S-curve (tau > 0, log evidence > 10; the differences' sigma at the grid's
    floor): the held-out error at most 0.5x the quadratic's (measured 0.2-0.3x), the prediction within 0.7-1.5x
    of it; the quadratic is called inadequate by ``stroke_nonlinearity`` (its cube column: the S-curve beyond a
    line), which is what widens its prediction."""
    for c, spline, quadratic in fitted["stroke-cubic"]:
        smooth = spline.leg_terms.stroke_smoothness
        assert smooth.bend_mm > 0.1 and smooth.sigma_mm < 0.01 and not smooth.declared and smooth.log_evidence > 10
        assert spline.layout.stroke_knots and spline.options.priors.stroke_bend_mm == smooth.bend_mm
        actual, before = _held_out_mm(c, "stroke-cubic", spline), _held_out_mm(c, "stroke-cubic", quadratic)
        assert actual <= 0.5 * before
        assert 0.7 <= spline.accuracy.predicted_position_mm / actual <= 1.5
        fired = {t["name"] for t in quadratic.accuracy.tests if t["significant"]}
        assert quadratic.accuracy.model_adequate is False and "stroke_nonlinearity" in fired
        assert spline.accuracy.model_adequate


def test_on_a_declared_stroke_the_spline_cuts_the_error_and_its_prediction_is_pessimistic(fitted):
    """The large-stroke preset (a declared stroke of 270 mm): held-out at most 0.5x the quadratic's, and the
    prediction never optimistic (>= 0.7x the actual). It is pessimistic, measured 1.4-2.2x over eight seeds
    (BENCHMARKS.md, bench adequacy): the S-curve's uncertainty toward the stroke's ends, which the 50 poses reach
    less often than the targets do."""
    for c, spline, quadratic in fitted["large-stroke cubic"]:
        assert spline.leg_terms.stroke_smoothness.spline
        actual = _held_out_mm(c, "stroke-cubic", spline)
        assert actual <= 0.5 * _held_out_mm(c, "stroke-cubic", quadratic)
        assert spline.accuracy.predicted_position_mm >= 0.7 * actual


def test_a_quadratic_stroke_error_keeps_the_quadratic(fitted):
    """On a quadratic error the evidence stays below the Bayes factor: the stroke term is the quadratic (no
    spline columns, 0 priors), its test the quadratic's (12 parameters)."""
    for _, spline, _ in fitted["stroke"]:
        smooth = spline.leg_terms.stroke_smoothness
        assert not smooth.spline and smooth.bend_mm == smooth.sigma_mm == 0.0 and not spline.layout.stroke_knots
        assert smooth.log_evidence < np.log(20.0)
        assert spline.leg_terms.tests[0].n_parameters == 12 and spline.leg_terms.tests[0].supported
        assert "no strong evidence" in smooth.sentence


def test_declared_priors_are_used_as_declared(fitted):
    _, _, quadratic = fitted["stroke"][0]
    smooth = quadratic.leg_terms.stroke_smoothness
    assert smooth.declared and smooth.bend_mm == smooth.sigma_mm == 1e-6 and smooth.log_evidence is None
    assert quadratic.layout.stroke_knots  # the spline part, held at the quadratic by its priors


def test_the_document_and_the_commands_carry_the_spline(fitted):
    c, spline, _ = fitted["stroke-cubic"][0]
    doc = spline.to_dict()
    assert np.array(doc["leg_terms"]["estimates"]["stroke_mm"]).shape == (6, 5)
    assert doc["leg_terms"]["stroke_smoothness"]["bend_mm"] == spline.leg_terms.stroke_smoothness.bend_mm
    back = CalibrationResult.from_dict(doc)
    assert back.layout == spline.layout and back.leg_terms == spline.leg_terms
    legs_terms = LegCorrection.from_result_block(doc["leg_terms"])
    assert legs_terms.layout.stroke_knots
    np.testing.assert_array_equal(legs_terms.coefficients, spline.leg_correction().coefficients)
    targets = c.held_out_poses[0][:20]
    answer = use_cases.inverse_kinematics(spline.model, poses_rad_to_deg(targets), leg_terms=legs_terms)
    back_poses = use_cases.forward_kinematics(spline.model, np.array(answer["leg_lengths"]), leg_terms=legs_terms)
    np.testing.assert_allclose(np.array(back_poses["poses"]), poses_rad_to_deg(targets), atol=1e-6)


def test_auto_scores_the_stroke_candidate_with_its_spline(fitted):
    """``--terms auto`` on the S-curve (seed 0): the stroke candidate is cross-validated with the spline part it
    would take, so it is chosen over the scale errors (which, against the quadratic, won 19 of 20 in bench
    adequacy), the chosen model carries the spline, and its held-out error is the spline's within 10 %."""
    c, spline, _ = fitted["stroke-cubic"][0]
    auto = calibrate(with_leg_error(c.sessions[0], "stroke-cubic", SIZE_MM), CalibrationOptions(terms="auto"))
    assert "stroke" in auto.term_selection["chosen"] and auto.layout.stroke_knots
    stroke_row = next(r for r in auto.term_selection["candidates"] if r["terms"] == ["stroke"])
    assert stroke_row["cross_validated"]
    assert _held_out_mm(c, "stroke-cubic", auto) <= 1.1 * _held_out_mm(c, "stroke-cubic", spline)


def test_a_singular_information_keeps_the_quadratic_and_says_why(fitted, monkeypatch):
    from factors.terms import smoothness

    def singular(*_args):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(smoothness, "spline_score", singular)
    _, session = _machine("stroke-cubic", 0)
    result = calibrate(session, STROKE)
    smooth = result.leg_terms.stroke_smoothness
    assert not smooth.spline and smooth.log_evidence is None and not result.layout.stroke_knots
    assert "singular" in smooth.sentence
