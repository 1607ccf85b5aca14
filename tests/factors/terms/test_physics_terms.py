"""The pose-dependent condition terms: ``gravity-statics`` (the platform's statics) and ``thermal-plates``.

Truths from our own simulator (:mod:`kinematics.simulate_mismatch`: the statics' forces at the true pose
and geometry, the rings scaled exactly), independent of the estimator's linear features. Set-up of
``subcal bench conditions`` (physics rows): six sessions of 30 poses, mid noise with impulses, held out at
(30, 12) and (60, 18). The statistical targets are measured in BENCHMARKS.md; these tests hold single
seeded trials to the same bounds.
"""

from __future__ import annotations

import numpy as np
import pytest

from factors.options import CalibrationOptions
from factors.problem.core import State
from factors.problem.priors import prior_mean_for, prior_sigmas_for
from factors.result.document import CalibrationResult
from factors.solve.pipeline import build_problem, calibrate
from kinematics.campaign import combine_sessions
from kinematics.conditions import ConditionTerms, condition_features, leg_features, plate_features
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths_at, leg_vectors
from kinematics.parameters import ParameterLayout
from kinematics.rotations import rpy_to_matrix
from kinematics.simulate import latin_hypercube_poses, noise_for_level
from kinematics.simulate_mismatch import draw_truth, held_out_errors, simulate_mismatch_campaign
from kinematics.statics import STANDARD_GRAVITY, gravity_direction, leg_forces, payload_wrench, statics_features
from tests.factors.solve.test_leg_factor import assert_factor_matches_numerical_derivative

SIX = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0), (30.0, 18.0), (60.0, 8.0))
HELD_OUT = ((30.0, 12.0), (60.0, 18.0))
ALL_TERMS = ["gravity-statics", "thermal-plates"]


def _poses(preset: str, n: int, seed: int) -> np.ndarray:
    p = PRESETS[preset]
    return latin_hypercube_poses(p.workspace, p.geometry.home_pose, n, 1.0, np.random.default_rng(seed))


@pytest.mark.parametrize("preset", ["paper", "large-stroke"])
def test_leg_forces_balance_the_payload_by_an_independent_force_balance(preset):
    """Sum of leg forces and their moments about the centre of mass cancel the weight, leg by leg in a loop."""
    g = PRESETS[preset].geometry
    poses = _poses(preset, 5, 1)
    mass, com = 120.0, np.array([40.0, -25.0, 300.0])
    for el in (5.0, 45.0, 88.0):
        forces = leg_forces(g, poses, payload_wrench(poses, np.full(5, el), mass, com))
        weight = mass * STANDARD_GRAVITY * gravity_direction(np.array([el]))[0]
        for n, q in enumerate(poses):
            R = rpy_to_matrix(q[3:])
            centre = q[:3] + R @ com
            total_force, total_moment = weight.copy(), np.zeros(3)
            for i in range(6):
                p_i = q[:3] + R @ g.platform_joints[i]
                axis = (p_i - g.base_joints[i]) / np.linalg.norm(p_i - g.base_joints[i])
                total_force += forces[n, i] * axis
                total_moment += np.cross(p_i - centre, forces[n, i] * axis)
            np.testing.assert_allclose(total_force, 0.0, atol=1e-9 * mass * STANDARD_GRAVITY)
            np.testing.assert_allclose(total_moment, 0.0, atol=1e-9 * mass * STANDARD_GRAVITY * 1e3)


def test_statics_features_are_the_payloads_force_change_and_vanish_at_home(paper):
    g = paper.geometry
    poses = _poses("paper", 6, 2)
    el = np.linspace(10.0, 85.0, 6)
    com = np.array([30.0, 10.0, 300.0])
    f = statics_features(g, poses, el)
    home = np.tile(g.home_pose, (6, 1))
    weight = payload_wrench(poses, el, 1.0 / STANDARD_GRAVITY, com)  # 1 N at com
    expected = leg_forces(g, poses, weight) - leg_forces(g, home, payload_wrench(home, el, 1.0 / STANDARD_GRAVITY, com))
    np.testing.assert_allclose(f @ np.r_[1.0, com / 1000.0], expected, atol=1e-12)
    np.testing.assert_allclose(statics_features(g, home, el), 0.0, atol=1e-15)


def test_plate_features_match_the_exactly_scaled_rings_to_second_order(paper):
    g = paper.geometry
    poses = _poses("paper", 8, 3)
    dT = np.linspace(-10.0, 10.0, 8)
    beta = np.array([2.3e-5, 1.2e-5])
    R = rpy_to_matrix(poses[:, 3:])
    platform = np.einsum("njk,ik->nij", R, g.platform_joints) * (1 + beta[1] * dT)[:, None, None]
    scaled = poses[:, None, :3] + platform - g.base_joints * (1 + beta[0] * dT)[:, None, None]
    exact = np.linalg.norm(scaled, axis=-1) - np.linalg.norm(leg_vectors(g, poses), axis=-1)
    assert np.abs(exact).max() > 0.03  # mm: the effect is real (paper rings, 10 K)
    # the features are minus the change per unit coefficient; second order ~ (beta dT r)^2 / |L|
    np.testing.assert_allclose(-plate_features(g, poses, dT) @ beta, exact, atol=2e-4)


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_leg_jacobian_with_the_pose_terms_matches_central_differences(frame, rng):
    truth = draw_truth(PRESETS["paper"].geometry, "statics", 0)
    c = simulate_mismatch_campaign(
        PRESETS["paper"].geometry,
        PRESETS["paper"].workspace,
        noise_for_level("mid"),
        truth,
        SIX[:4],
        n_samples=5,
        seed=0,
    )
    session = combine_sessions(c.sessions)
    if frame == "tracker":
        from dataclasses import replace

        session = replace(session, frame="tracker")
    options = CalibrationOptions(terms=ALL_TERMS, scale_factors=True, share_base_T_tracker=True)
    problem = build_problem(session, options)
    assert problem.layout.per_leg == 17
    theta = problem.prior_mean + rng.uniform(-0.5, 0.5, problem.n_params) * (np.array(problem.layout.units) != "1/K")
    state = State(theta, problem.initial_state().poses)
    G = problem.evaluate(state).G
    # each unit its own step: legs of ~600 mm round off at 1e-13 mm, ds is the one nonlinear column
    steps = np.select(
        [np.array(problem.layout.units) == "1/K", np.array(problem.layout.units) == "1"], [1e-7, 1e-6], 1e-3
    )
    k = problem.layout.per_leg
    for j in range(problem.n_params):
        leg, column = divmod(j, k)
        step = np.zeros(problem.n_unknowns)
        step[j] = steps[j]
        plus = problem.evaluate(State(theta + step[: problem.n_params], state.poses), want_jacobian=False).r
        minus = problem.evaluate(State(theta - step[: problem.n_params], state.poses), want_jacobian=False).r
        numeric = (plus - minus) / (2 * steps[j])
        np.testing.assert_allclose(G[:, leg, column], numeric[:, leg], rtol=1e-6, atol=1e-7)


def test_gtsam_factor_with_seventeen_dimensional_leg_variables_matches_numerical_derivative(rng):
    truth = draw_truth(PRESETS["paper"].geometry, "plates", 1)
    p = PRESETS["paper"]
    c = simulate_mismatch_campaign(p.geometry, p.workspace, noise_for_level("mid"), truth, SIX[:4], n_samples=5)
    problem = build_problem(combine_sessions(c.sessions), CalibrationOptions(terms=ALL_TERMS, scale_factors=True))
    assert problem.layout.per_leg == 17
    units = np.array(problem.layout.units)
    theta = problem.prior_mean + rng.uniform(-0.5, 0.5, problem.n_params) * (units != "1/K")
    # whitened errors of ~1e3 (random pose terms): a step of 1e-4 keeps the rounding below 1e-8
    assert_factor_matches_numerical_derivative(problem, theta, 7, delta=1e-4, atol=1e-6, rtol=1e-6)


def test_terms_bring_their_base_terms_and_count_shared_coefficients_once():
    options = CalibrationOptions(terms=ALL_TERMS)
    assert options.terms == ["gravity", "gravity-statics", "thermal", "thermal-plates"]
    layout = ParameterLayout.for_terms(False, options.terms)
    assert layout.per_leg == 7 + 2 + 4 + 1 + 2
    assert layout.term_dof("thermal-plates") == 2 and layout.term_dof("gravity-statics") == 24
    C = layout.shared_constraints()
    theta = np.zeros(layout.n_params)
    theta[layout.term_indices("thermal-plates")] = np.tile([2e-5, 1e-5], 6)
    np.testing.assert_array_equal(C @ theta, 0.0)  # equal across the legs: the ties hold
    assert C.shape == (10, layout.n_params)
    with pytest.raises(ValueError):
        ParameterLayout(statics=True)
    assert ParameterLayout.from_names(layout.names) == layout


def test_materials_set_the_expansion_priors_and_a_shared_prior_is_the_stated_one():
    options = CalibrationOptions.from_dict(
        {"terms": ["thermal-plates"], "materials": {"legs": "steel", "base": "aluminium", "platform": "invar"}}
    )
    layout = ParameterLayout.for_terms(False, options.terms)
    mean, sigmas = prior_mean_for(layout, options), prior_sigmas_for(layout, options)
    blocks = layout.blocks(mean)
    assert blocks[0, layout.column("tb")] == pytest.approx(2.3e-5) and blocks[3, layout.column("tp")] == 1.2e-6
    # six legs each carry a prior on the one shared value: together they hold it to the material's sigma
    tb = layout.blocks(sigmas)[:, layout.column("tb")]
    assert 1 / np.sqrt(np.sum(1 / tb**2)) == pytest.approx((2.45e-5 - 2.1e-5) / 4)
    with pytest.raises(InputError) as err:
        CalibrationOptions.from_dict({"materials": {"base": "wood"}})
    assert "options.materials.base" in err.value.field


def test_ik_and_fk_at_conditions_with_the_pose_terms_are_inverse(paper, rng):
    g = paper.geometry
    terms = ConditionTerms(
        np.array([50.0, 12.0]),
        rng.uniform(-0.1, 0.1, (6, 2)),
        np.full(6, 1.2e-5),
        statics=rng.uniform(-0.5, 0.5, (6, 4)),
        plates=np.array([2.3e-5, 2.3e-5]),
    )
    poses = _poses("paper", 6, 4)
    c = np.tile([20.0, 2.0], (6, 1))
    commands = leg_lengths_at(g, poses, terms, c)
    static = terms.static_from_commands(g, commands, c)  # poses from the forward kinematics
    reached = forward_kinematics(g, static, initial=poses).poses
    np.testing.assert_allclose(reached, poses, atol=1e-8)
    # at the reference conditions only the statics' pose dependence remains (zero at home)
    home = np.tile(g.home_pose, (2, 1))
    at_reference = leg_lengths_at(g, home, terms, np.tile(terms.reference, (2, 1)))
    np.testing.assert_allclose(at_reference, leg_lengths_at(g, home), atol=1e-12)
    back = ConditionTerms.from_dict(terms.to_dict())
    np.testing.assert_array_equal(back.statics, terms.statics)
    np.testing.assert_array_equal(back.plates, terms.plates)
    with pytest.raises(ValueError):
        terms.length_changes(c)  # the pose terms need the poses


def test_features_at_poses_carry_the_leg_features(paper):
    poses = _poses("paper", 3, 5)
    c = np.array([[30.0, 10.0], [50.0, 15.0], [70.0, 5.0]])
    f = condition_features(c, np.array([45.0, 12.0]), paper.geometry, poses)
    assert f.shape == (3, 3 + 36)
    np.testing.assert_array_equal(f[:, :3], condition_features(c, np.array([45.0, 12.0])))
    np.testing.assert_array_equal(leg_features(f)[..., :4], statics_features(paper.geometry, poses, c[:, 0]))
    with pytest.raises(ValueError):
        leg_features(f[:, :3])


def _campaign(kind: str, seed: int, preset: str = "paper", size: float | None = None):
    p = PRESETS[preset]
    truth = draw_truth(p.geometry, kind, seed, size)
    return simulate_mismatch_campaign(
        p.geometry,
        p.workspace,
        noise_for_level("mid"),
        truth,
        SIX,
        n_samples=30,
        held_out_conditions=HELD_OUT,
        seed=seed,
    )


def _held_out_mm(c, r) -> float:
    return float(held_out_errors(c, r.model, r.condition_terms)[0].mean())


@pytest.mark.parametrize("preset", ["paper", "large-stroke"])
def test_the_statics_term_predicts_a_statics_truth_that_the_per_leg_curve_cannot(preset):
    c = _campaign("statics", 3, preset)
    today = calibrate(c.sessions, CalibrationOptions(terms=["gravity", "thermal"]))
    statics = calibrate(c.sessions, CalibrationOptions(terms=["gravity-statics", "thermal"]))
    assert statics.converged and statics.layout.statics
    assert _held_out_mm(c, statics) <= 0.7 * _held_out_mm(c, today)
    rms = np.sqrt(np.mean(held_out_errors(c, statics.model, statics.condition_terms)[0] ** 2))
    predicted = np.sqrt(
        np.mean(
            [
                statics.predicted_squared_errors_at(q, h)[0].mean()
                for q, h in zip(c.held_out_poses, c.held_out_conditions, strict=True)
            ]
        )
    )
    assert 0.7 <= predicted / rms <= 1.3
    back = CalibrationResult.from_dict(statics.to_dict())
    np.testing.assert_array_equal(back.condition_terms.statics, statics.condition_terms.statics)


def test_auto_chooses_statics_for_a_statics_truth_and_todays_terms_for_todays_truth():
    chosen = calibrate(_campaign("statics", 4).sessions, CalibrationOptions(terms="auto"))
    assert "gravity-statics" in chosen.term_selection["chosen"]
    kept = calibrate(_campaign("control", 4).sessions, CalibrationOptions(terms="auto"))
    assert kept.term_selection["chosen"] == ["gravity", "thermal"]


def test_the_plates_term_reports_leg_and_plate_coefficients_near_the_truth():
    c = _campaign("plates", 5)
    truth = c.truth
    today = calibrate(c.sessions, CalibrationOptions(terms=["gravity", "thermal"]))
    alpha_today = today.condition_terms.thermal.mean()
    assert alpha_today < 0.7 * truth.terms.thermal.mean()  # the rings' expansion hides in alpha: wrong
    declared = CalibrationOptions(
        terms=["gravity", "thermal-plates"], materials={"legs": "steel", "base": "aluminium", "platform": "aluminium"}
    )
    undeclared = CalibrationOptions(terms=["gravity", "thermal-plates"])
    for options in (declared, undeclared):
        r = calibrate(c.sessions, options)
        assert r.converged and r.layout.plates
        terms = r.condition_terms
        assert abs(terms.thermal.mean() / truth.terms.thermal.mean() - 1) <= 0.2
        assert np.all(np.abs(terms.plates / truth.size - 1) <= 0.25)
        assert _held_out_mm(c, r) <= 1.05 * _held_out_mm(c, today)
    test = next(t for t in r.conditions.tests if t.term == "thermal-plates")
    assert test.n_parameters == 2


def test_a_declared_payload_leaves_one_compliance_per_leg():
    from dataclasses import replace

    from kinematics.geometry import Geometry
    from kinematics.payload import Payload
    from kinematics.statics import STANDARD_GRAVITY

    c = _campaign("statics", 6, "large-stroke")
    # the simulator's load: a 1 N weight 300 mm above the platform origin (compliance scaled to the sag)
    payload = Payload(1 / STANDARD_GRAVITY, np.array([0.0, 0.0, 300.0]))
    declared = [replace(s, geometry=replace(s.geometry, payload=payload)) for s in c.sessions]
    free = calibrate(c.sessions, CalibrationOptions(terms=["gravity-statics", "thermal"]))
    tied = calibrate(declared, CalibrationOptions(terms=["gravity-statics", "thermal"]))
    assert next(t for t in tied.conditions.tests if t.term == "gravity-statics").n_parameters == 6
    assert _held_out_mm(c, tied) <= 1.05 * _held_out_mm(c, free)
    compliance = -tied.condition_terms.statics[:, 0] / (payload.mass_kg * STANDARD_GRAVITY)
    np.testing.assert_allclose(compliance, c.truth.compliance, rtol=0.2)
    doc = declared[0].geometry.to_dict()
    assert Geometry.from_dict(doc).payload.mass_kg == pytest.approx(payload.mass_kg)
    with pytest.raises(InputError) as err:
        Geometry.from_dict({**doc, "payload": {"mass_kg": -3, "center_of_mass_mm": [0, 0, 300]}})
    assert err.value.field == "geometry.payload.mass_kg" and "kg" in err.value.message
    with pytest.raises(InputError) as err:
        Geometry.from_dict({**doc, "payload": {"mass_kg": 3, "center_of_mass_mm": [0, 300]}})
    assert err.value.field == "geometry.payload.center_of_mass_mm"
