"""The backlash leg term in the calibration (factors.solve.pipeline, factors.terms): its Jacobian, what it
recovers, how it is tested, chosen and refused, and the commands it makes.

Truths are the mismatch simulator's (kinematics.simulate_mismatch): a play of 0.03 mm in every leg's nut (the
legs lag their commands by the play after each move), paper geometry, one session of 50 poses in a random
order at (45 deg, 10 C), mid noise with the paper's impulses; held out 200 targets commanded in their order.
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
from kinematics.leg_terms import LegCorrection
from kinematics.metrics import pose_errors
from kinematics.rotations import poses_rad_to_deg
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign
from kinematics.simulate_mismatch import draw_truth, simulate_mismatch_campaign
from tests.factors.solve.test_leg_factor import assert_factor_matches_numerical_derivative
from tests.factors.terms.test_condition_terms import assert_leg_jacobian_matches_central_differences

PLAY_MM = 0.03
AT = ((45.0, 10.0),)
BACKLASH = CalibrationOptions(terms=["backlash"])


def mismatch_campaign(kind: str, seed: int, size: float | None = None, preset: str = "paper"):
    """One session of 50 poses of the mismatch simulator's ``kind`` machine (``size``, default per kind) at AT,
    and 200 held-out targets."""
    p = PRESETS[preset]
    truth = draw_truth(p.geometry, kind, seed, size)
    return simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), truth, AT, n_samples=50, held_out_conditions=AT,
        n_held_out=200, seed=seed,
    )  # fmt: skip


def _campaign(kind: str, seed: int):
    return mismatch_campaign(kind, seed, PLAY_MM if kind == "backlash" else None)


def held_out_mm(campaign, result: CalibrationResult) -> float:
    """Mean position error (mm) of the held-out targets commanded in order by ``result`` (its leg terms with
    them) on the true machine."""
    condition, targets = campaign.held_out_conditions[0], campaign.held_out_poses[0]
    at = np.tile(condition, (targets.shape[0], 1))
    commands = leg_lengths_at(result.model, targets, result.condition_terms, at)
    if (legs := result.leg_correction()) is not None:
        commands = legs.commands(commands, result.model.length_scales)
    reached = campaign.truth.reached(commands, at, targets, len(campaign.sessions))
    return float(pose_errors(reached, targets)[0].mean())


@pytest.fixture(scope="module")
def played():
    """Three seeded campaigns of a machine with play, each calibrated without and with the term."""
    out = []
    for seed in range(3):
        c = _campaign("backlash", seed)
        out.append((c, calibrate(c.sessions[0]), calibrate(c.sessions[0], BACKLASH)))
    return out


def test_leg_jacobian_with_backlash_matches_central_differences(rng):
    p = PRESETS["paper"]
    c = simulate_conditions_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0)), n_samples=6,
        seed=1,
    )  # fmt: skip
    options = CalibrationOptions(terms=["gravity", "thermal", "backlash"], scale_factors=True)
    problem = build_problem(combine_sessions(c.sessions), options)
    assert np.any(problem.leg_basis != 0) and problem.leg_basis.shape == (problem.n_samples, 6, 1)
    theta = rng.uniform(-1, 1, problem.n_params)
    theta[problem.layout.term_indices("thermal")] = 1.3e-5
    assert_leg_jacobian_matches_central_differences(problem, theta)


def test_gtsam_factor_with_backlash_matches_numerical_derivative(rng):
    c = _campaign("backlash", 0)
    problem = build_problem(c.sessions[0], BACKLASH)
    assert problem.layout.per_leg == 8
    theta = rng.uniform(-0.5, 0.5, problem.n_params)
    for sample in (0, 7):  # the first sample has no approach direction, the eighth has
        assert_factor_matches_numerical_derivative(problem, theta, sample)


def test_the_term_recovers_the_play_and_cuts_the_held_out_error(played):
    """k_i = -play within 4 sigma and 0.005 mm; held-out error at most 0.6x the model's without the term (the
    issue's target), and the prediction within 0.7-1.5x of the actual error."""
    for c, static, with_term in played:
        k, sigma = with_term.backlash_mm, with_term.layout.blocks(with_term.std)[:, with_term.layout.column("bk")]
        assert np.all(np.abs(k + PLAY_MM) < np.minimum(4 * sigma, 0.005)), (k, sigma)
        test = with_term.leg_terms.tests[0]
        assert test.term == "backlash" and test.supported and test.n_parameters == 6
        actual = held_out_mm(c, with_term)
        assert actual <= 0.6 * held_out_mm(c, static)
        assert 0.7 <= with_term.accuracy.predicted_position_mm / actual <= 1.5


def test_the_term_is_dropped_on_a_machine_without_play():
    c = _campaign("control", 4)
    static, asked = calibrate(c.sessions[0]), calibrate(c.sessions[0], BACKLASH)
    assert asked.leg_terms.terms == () and asked.leg_terms.dropped == ("backlash",)
    assert not asked.layout.backlash and asked.backlash_mm is None
    np.testing.assert_array_equal(asked.theta, static.theta)
    assert any("do not support the backlash term" in w for w in asked.warnings)


def test_auto_adds_the_backlash_term_only_where_it_predicts_better(played):
    c, _, with_term = played[0]
    auto = calibrate(c.sessions[0], CalibrationOptions(terms="auto"))
    assert auto.term_selection["chosen"] == ["backlash"]
    np.testing.assert_allclose(auto.theta, with_term.theta, rtol=1e-9, atol=1e-12)
    control = calibrate(_campaign("control", 4).sessions[0], CalibrationOptions(terms="auto"))
    assert control.term_selection["chosen"] == []
    row = next(r for r in control.term_selection["candidates"] if r["terms"] == ["backlash"])
    assert not row["eligible"] and row["identifiable"] is None and "not fitted: the backlash test" in row["reason"]


def test_samples_that_approach_a_leg_from_one_side_refuse_the_term():
    session = _campaign("backlash", 0).sessions[0]
    order = np.argsort(session.leg_lengths[:, 1])  # leg 2 only ever moves up
    from dataclasses import replace

    conditions = None if session.conditions is None else session.conditions[order]
    monotone = replace(
        session, leg_lengths=session.leg_lengths[order], poses=session.poses[order], conditions=conditions
    )
    with pytest.raises(InputError) as exc:
        calibrate(monotone, BACKLASH)
    assert exc.value.field == "options.terms" and "leg 2 has" in exc.value.message and "0 down" in exc.value.message


def test_the_result_document_carries_the_term(played):
    _, _, with_term = played[0]
    doc = with_term.to_dict()
    assert doc["leg_terms"]["approach"] == "sequence"
    assert [p["name"] for p in doc["parameters"]][7] == "bk1"
    back = CalibrationResult.from_dict(doc)
    np.testing.assert_array_equal(back.backlash_mm, with_term.backlash_mm)
    assert back.leg_terms == with_term.leg_terms


@pytest.mark.parametrize("approach", ["sequence", "below", "above", "none"])
def test_commands_with_backlash_reach_the_targets_and_fk_inverts_them(played, approach):
    c, _, with_term = played[0]
    targets = c.held_out_poses[0][:20]
    legs_terms = LegCorrection.from_result_block(with_term.to_dict()["leg_terms"], approach)
    answer = use_cases.inverse_kinematics(with_term.model, poses_rad_to_deg(targets), leg_terms=legs_terms)
    assert answer["leg_terms"]["approach"] == approach and answer["leg_terms"]["terms"] == ["backlash"]
    legs = np.array(answer["leg_lengths"])
    back = use_cases.forward_kinematics(with_term.model, legs, leg_terms=legs_terms)
    np.testing.assert_allclose(np.array(back["poses"]), poses_rad_to_deg(targets), atol=1e-6)
    static = leg_lengths_at(with_term.model, targets)
    shift = (static - legs) * with_term.model.length_scales  # k d
    if approach == "none":
        np.testing.assert_allclose(shift, 0.0, atol=1e-12)
    else:
        d = {"below": 1.0, "above": -1.0}.get(approach)
        if d is not None:
            np.testing.assert_allclose(shift, np.tile(d * with_term.backlash_mm, (20, 1)), atol=1e-9)
