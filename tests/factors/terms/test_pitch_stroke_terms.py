"""The pitch and stroke leg terms in the calibration (factors.solve.pipeline, factors.terms, kinematics.leg_terms):
their Jacobian, what they recover, how they are chosen, the commands they make and the document they leave.

Truths are the mismatch simulator's (kinematics.simulate_mismatch): a lead screw's periodic error of 0.03 mm at a
5 mm lead (a random phase per leg; paper geometry), and a quadratic stroke error of 0.15 mm at the ends of the
declared stroke (the large-stroke preset, legs 650-920 mm); one session of 50 poses in a random order at
(45 deg, 10 C), mid noise with the paper's impulses; held out 200 targets commanded in their order.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.services import use_cases
from factors.options import CalibrationOptions
from factors.result.document import CalibrationResult
from factors.solve.pipeline import build_problem, calibrate
from kinematics.campaign import combine_sessions
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths_at
from kinematics.leg_terms import LegCorrection, leg_basis
from kinematics.rotations import poses_rad_to_deg
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign
from tests.factors.solve.test_leg_factor import assert_factor_matches_numerical_derivative
from tests.factors.terms.test_backlash_term import held_out_mm, mismatch_campaign
from tests.factors.terms.test_condition_terms import assert_leg_jacobian_matches_central_differences

PITCH = CalibrationOptions(terms=["pitch"], pitch_lead_mm=5.0)
STROKE = CalibrationOptions(terms=["stroke"])
CASES = {"pitch": ("paper", 0.03, PITCH), "stroke": ("large-stroke", 0.15, STROKE)}


def _campaign(kind: str, seed: int):
    preset, size, _ = CASES.get(kind, ("paper", None, None))
    return mismatch_campaign(kind, seed, size, preset)


@pytest.fixture(scope="module")
def fitted():
    """Per kind, two seeded campaigns, each calibrated without and with the matching term."""
    out = {}
    for kind, (_, _, options) in CASES.items():
        out[kind] = []
        for seed in range(2):
            c = _campaign(kind, seed)
            out[kind].append((c, calibrate(c.sessions[0]), calibrate(c.sessions[0], options)))
    return out


@pytest.mark.parametrize("scale_factors", [False, True])
def test_leg_jacobian_with_every_leg_term_matches_central_differences(rng, scale_factors):
    p = PRESETS["large-stroke"]
    c = simulate_conditions_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0)), n_samples=6,
        seed=1,
    )  # fmt: skip
    terms = ["gravity", "thermal", "backlash", "pitch", "stroke"]
    options = CalibrationOptions(terms=terms, pitch_lead_mm=5.0, scale_factors=scale_factors)
    problem = build_problem(combine_sessions(c.sessions), options)
    assert problem.layout.stroke_mm == tuple(map(tuple, p.geometry.stroke_mm))  # the declared stroke
    assert problem.leg_basis.shape[-1] == 1 + 2 + (1 if scale_factors else 2)
    theta = rng.uniform(-1, 1, problem.n_params)
    theta[problem.layout.term_indices("thermal")] = 1.3e-5
    assert_leg_jacobian_matches_central_differences(problem, theta)


def test_gtsam_factor_with_pitch_and_stroke_matches_numerical_derivative(rng):
    c = _campaign("pitch", 0)
    problem = build_problem(c.sessions[0], CalibrationOptions(terms=["pitch", "stroke"], pitch_lead_mm=5.0))
    assert problem.layout.per_leg == 7 + 2 + 2
    theta = rng.uniform(-0.5, 0.5, problem.n_params)
    for sample in (0, 7):
        assert_factor_matches_numerical_derivative(problem, theta, sample)


@pytest.mark.parametrize("kind", list(CASES))
def test_the_term_recovers_the_error_and_cuts_the_held_out_error(fitted, kind):
    """Supported, the held-out error at most 0.6x the model's without the term (the issue's target; measured
    0.24-0.31x for pitch, 0.10-0.14x for stroke) and the prediction within 0.7-1.5x of the actual error."""
    for c, static, with_term in fitted[kind]:
        test = with_term.leg_terms.tests[0]
        assert test.term == kind and test.supported and test.n_parameters == 12
        actual = held_out_mm(c, with_term)
        assert actual <= 0.6 * held_out_mm(c, static), kind
        assert 0.7 <= with_term.accuracy.predicted_position_mm / actual <= 1.5, kind
        assert with_term.accuracy.model_adequate


def test_the_pitch_amplitude_and_the_stroke_curve_are_the_truths(fitted):
    """Pitch: each leg's amplitude sqrt(a^2 + b^2) within 0.008 mm of 0.03; stroke: each leg's curve over its
    declared stroke within 0.03 mm of 0.15 u^2 (at u = -1, 0, 1)."""
    for _, _, with_term in fitted["pitch"]:
        amplitude = np.hypot(*np.array(with_term.leg_correction().estimates()["pitch_mm"]).T)
        np.testing.assert_allclose(amplitude, 0.03, atol=0.008)
    for _, _, with_term in fitted["stroke"]:
        legs = with_term.leg_correction()
        low, high = np.array(with_term.layout.stroke_mm).T
        curve = {}
        for u in (-1.0, 0.0, 1.0):  # the constant is dl's: compare the curves' changes from u = 0
            commands = np.tile(0.5 * (low + high) + u * 0.5 * (high - low), (1, 1))
            curve[u] = np.einsum("nij,ij->i", leg_basis(legs.layout, commands), legs.coefficients)
        for u in (-1.0, 1.0):
            np.testing.assert_allclose(curve[u] - curve[0.0], 0.15 * u**2, atol=0.03)


def test_pitch_needs_a_lead():
    with pytest.raises(InputError) as exc:
        calibrate(_campaign("pitch", 0).sessions[0], CalibrationOptions(terms=["pitch"]))
    assert exc.value.field == "options.pitch_lead_mm" and "mm" in exc.value.message


def test_auto_chooses_the_term_and_finds_the_lead(fitted):
    for kind in CASES:
        c, _, with_term = fitted[kind][0]
        auto = calibrate(c.sessions[0], CalibrationOptions(terms="auto"))
        assert auto.term_selection["chosen"] == [kind]
        np.testing.assert_allclose(auto.theta, with_term.theta, rtol=1e-9, atol=1e-12)
    pitch = calibrate(fitted["pitch"][0][0].sessions[0], CalibrationOptions(terms="auto"))
    assert pitch.leg_terms.pitch_lead_mm == 5.0 and pitch.options.pitch_lead_mm == 5.0  # the pitch test's lead


def test_the_result_document_carries_the_terms_and_their_constants(fitted):
    for kind in CASES:
        _, _, with_term = fitted[kind][0]
        doc = with_term.to_dict()
        back = CalibrationResult.from_dict(doc)
        assert back.layout == with_term.layout and back.leg_terms == with_term.leg_terms
        np.testing.assert_array_equal(back.leg_correction().coefficients, with_term.leg_correction().coefficients)
    doc = fitted["pitch"][0][2].to_dict()
    del doc["leg_terms"]["pitch_lead_mm"]
    with pytest.raises(InputError) as exc:
        CalibrationResult.from_dict(doc)
    assert exc.value.field == "leg_terms.pitch_lead_mm"


@pytest.mark.parametrize("kind", list(CASES))
def test_commands_with_the_terms_reach_the_targets_and_fk_inverts_them(fitted, kind):
    c, _, with_term = fitted[kind][0]
    targets = c.held_out_poses[0][:20]
    legs_terms = LegCorrection.from_result_block(with_term.to_dict()["leg_terms"])
    answer = use_cases.inverse_kinematics(with_term.model, poses_rad_to_deg(targets), leg_terms=legs_terms)
    assert answer["leg_terms"]["terms"] == [kind] and f"leg terms ({kind})" in answer["leg_terms"]["note"]
    legs = np.array(answer["leg_lengths"])
    static = leg_lengths_at(with_term.model, targets)
    assert np.max(np.abs(legs - static)) > 0.005  # the term moved the commands
    back = use_cases.forward_kinematics(with_term.model, legs, leg_terms=legs_terms)
    np.testing.assert_allclose(np.array(back["poses"]), poses_rad_to_deg(targets), atol=1e-6)
