"""Condition terms (gravity, thermal) and multi-session calibration: model, checks, tests, targets.

The targets are the issue's protocol (docs/conditions.md): paper geometry, U(-1, 1) mm errors,
gravity a_i, b_i ~ U(-0.1, 0.1) mm, alpha_i = 1.2e-5 /K +- 10 %, four sessions of 30 poses at
(20, 15), (45, 5), (70, 20), (88, 10) (deg, C), mid noise; held out 30 poses at (30, 12), (60, 18).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from factors.options import CalibrationOptions
from factors.problem.base_frame import BaseFrameProblem
from factors.problem.core import State
from factors.problem.priors import prior_mean_for, prior_sigmas_for
from factors.result.document import CalibrationResult
from factors.solve.pipeline import build_problem, calibrate
from kinematics.campaign import combine_sessions
from kinematics.conditions import ConditionTerms, condition_features
from kinematics.errors import InputError
from kinematics.geometry import get_preset
from kinematics.inverse import leg_lengths
from kinematics.metrics import commanded_pose_errors_at
from kinematics.parameters import ParameterLayout
from kinematics.session import Session
from kinematics.simulate import latin_hypercube_poses, noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign
from kinematics.transforms import invert, matrix_pose, pose_matrix
from tests.factors.solve.test_leg_factor import assert_factor_matches_numerical_derivative

PROTOCOL = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))
BOTH = CalibrationOptions(terms=["gravity", "thermal"])


def _campaign(seed=0, terms=("gravity", "thermal"), conditions=PROTOCOL, preset="paper", n=30):
    p = get_preset(preset)
    return simulate_conditions_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), conditions, n_samples=n, seed=seed, terms=terms
    )


def _central(fn, x, eps):
    """Central differences of fn (array -> array) at x, one column per entry."""
    J = []
    for k in range(x.size):
        d = np.zeros_like(x)
        d[k] = eps
        J.append((fn(x + d) - fn(x - d)) / (2 * eps))
    return np.stack(J, axis=-1)


@pytest.mark.parametrize("scale_factors", [False, True])
def test_leg_jacobian_with_condition_terms_matches_central_differences(scale_factors, rng):
    c = _campaign(n=6)
    options = CalibrationOptions(terms=["gravity", "thermal"], scale_factors=scale_factors)
    problem = build_problem(combine_sessions(c.sessions), options)
    theta = rng.uniform(-1, 1, problem.n_params)
    theta[problem.layout.term_indices("thermal")] = 1.3e-5
    assert_leg_jacobian_matches_central_differences(problem, theta)


def assert_leg_jacobian_matches_central_differences(problem, theta: np.ndarray) -> None:
    """The problem's per-leg Jacobian at ``theta`` against central differences of its residuals, each parameter
    moving its own leg only."""
    G = problem.evaluate(State(theta)).G  # (N, 6, k)
    # units differ by 1e5 (mm against 1/K): step each parameter by its own scale
    steps = np.where(np.array(problem.layout.units) == "1/K", 1e-9, 1e-5)
    k = problem.layout.per_leg
    for j in range(problem.n_params):
        leg, column = divmod(j, k)
        step = np.zeros(problem.n_params)
        step[j] = steps[j]
        plus = problem.evaluate(State(theta + step), want_jacobian=False).r
        minus = problem.evaluate(State(theta - step), want_jacobian=False).r
        numeric = (plus - minus) / (2 * steps[j])
        np.testing.assert_allclose(G[:, leg, column], numeric[:, leg], rtol=1e-6, atol=1e-7)
        others = np.delete(numeric, leg, axis=1)
        assert np.all(others == 0)  # a parameter moves its own leg only


def test_gtsam_factor_with_ten_dimensional_leg_variables_matches_numerical_derivative(rng):
    c = _campaign(n=5)
    layout = ParameterLayout.for_terms(False, ("gravity", "thermal"))
    session = combine_sessions(c.sessions)
    problem = BaseFrameProblem(
        session,
        layout,
        prior_sigmas_for(layout, BOTH),
        prior_mean=prior_mean_for(layout, BOTH),
        reference=session.conditions.mean(axis=0),
    )
    theta = problem.prior_mean + rng.uniform(-0.5, 0.5, problem.n_params) * (np.array(layout.units) != "1/K")
    assert layout.per_leg == 10
    assert_factor_matches_numerical_derivative(problem, theta, 7)  # a sample of the second session


def test_tracker_frame_multi_session_pose_jacobian_matches_central_differences(rng):
    c = _campaign(n=6, conditions=PROTOCOL[:3])
    moved = []
    for k, s in enumerate(c.sessions):  # each session seen from its own tracker position
        X = pose_matrix(np.array([1500.0 + 100 * k, -300.0, 200.0, 0.1, -0.05 * k, 0.3]))
        Y = pose_matrix(np.array([5.0, 2.0, 30.0, 0.0, 0.0, 0.2]))
        moved.append(replace(s, poses=matrix_pose(invert(X) @ pose_matrix(s.poses) @ Y), frame="tracker"))
    options = CalibrationOptions(terms=["gravity", "thermal"])
    problem = build_problem(combine_sessions(moved), options)
    state = problem.initial_state()
    state = State(state.theta + rng.uniform(-0.3, 0.3, problem.n_params) * 1e-2, state.poses)
    assert len(state.poses) == 4  # base_T_tracker x3 and one platform_T_target
    P = problem.evaluate(state).P

    def r_of(delta):
        return problem.evaluate(state.retract(np.r_[np.zeros(problem.n_params), delta]), want_jacobian=False).r

    numeric = _central(r_of, np.zeros(P.shape[2]), 1e-6)
    np.testing.assert_allclose(P, numeric, rtol=1e-5, atol=1e-6)


def test_commands_and_static_lengths_are_inverse_and_vanish_at_reference(paper, rng):
    terms = ConditionTerms(np.array([40.0, 10.0]), rng.uniform(-0.1, 0.1, (6, 2)), np.full(6, 1.2e-5))
    static = leg_lengths(paper.geometry, latin_hypercube_poses(paper.workspace, paper.geometry.home_pose, 5, 1.0, rng))
    c = np.tile([75.0, -3.0], (5, 1))
    commands = terms.commands_from_static(paper.geometry, static, c)
    np.testing.assert_allclose(terms.static_from_commands(paper.geometry, commands, c), static, atol=1e-9)
    assert np.max(np.abs(commands - static)) > 0.05  # the terms matter at these conditions
    at_ref = terms.commands_from_static(paper.geometry, static, np.tile(terms.reference, (5, 1)))
    np.testing.assert_allclose(at_ref, static, atol=1e-12)


def test_session_conditions_per_session_and_per_sample(paper):
    doc = _campaign(n=3).sessions[0].to_dict()
    assert doc["conditions"] == {"elevation_deg": 20.0, "temperature_c": 15.0}
    s = Session.from_dict(doc)
    np.testing.assert_array_equal(s.conditions, np.tile([20.0, 15.0], (3, 1)))
    doc["samples"][1]["conditions"] = {"elevation_deg": 25.0, "temperature_c": 14.0}
    s = Session.from_dict(doc)
    np.testing.assert_array_equal(s.conditions[1], [25.0, 14.0])  # per sample overrides
    assert Session.from_dict(s.to_dict()).conditions.tolist() == s.conditions.tolist()
    del doc["conditions"]
    with pytest.raises(InputError, match=r"samples\[0\]\.conditions"):
        Session.from_dict(doc)
    for bad, match in (
        ({"elevation_deg": 20.0, "temperature_c": 288.0}, "Kelvin"),
        ({"elevation_deg": 20.0}, "temperature_c"),
        ({"elevation_deg": "20", "temperature_c": 5.0}, "elevation_deg.*deg"),
        ({"elevation_deg": 20.0, "temperature_c": 5.0, "humidity": 3}, "unknown fields"),
    ):
        with pytest.raises(InputError, match=match):
            Session.from_dict({**doc, "conditions": bad})


def test_sessions_without_conditions_calibrate_exactly_as_before(paper):
    c = _campaign(n=30, conditions=PROTOCOL[:1], terms=())
    plain = replace(c.sessions[0], conditions=None)
    a, b = calibrate(plain), calibrate(c.sessions[0])
    np.testing.assert_array_equal(a.theta, b.theta)
    assert a.conditions is None and b.conditions is None and a.n_params == 42


def test_terms_the_conditions_cannot_identify_are_refused(paper):
    c = _campaign(n=12)
    with pytest.raises(InputError, match=r"three or more distinct elevations.*2 \(20, 45 deg\)"):
        calibrate(c.sessions[:2], CalibrationOptions(terms=["gravity"]))
    one_temperature = [replace(s, conditions=np.tile([s.conditions[0, 0], 10.0], (s.n_samples, 1))) for s in c.sessions]
    with pytest.raises(InputError, match=r"'thermal' needs .* two or more distinct temperatures"):
        calibrate(one_temperature, CalibrationOptions(terms=["thermal"]))
    with pytest.raises(InputError, match=r"options.terms.*need conditions"):
        calibrate([replace(s, conditions=None) for s in c.sessions], BOTH)
    # three elevations, each at one temperature: temperature is a function of elevation
    with pytest.raises(InputError, match="cannot be separated"):
        calibrate(c.sessions[:3], BOTH)
    with pytest.raises(InputError, match=r"sessions\[1\]\.conditions"):
        calibrate([c.sessions[0], replace(c.sessions[1], conditions=None)], BOTH)


def test_nearly_collinear_conditions_are_warned_about():
    conditions = ((20.0, 5.0), (45.0, 10.0), (70.0, 15.2), (88.0, 19.0))  # temperature rises with elevation
    result = calibrate(_campaign(conditions=conditions, n=20).sessions, BOTH)
    assert any("confounded" in w for w in result.warnings)
    assert not any("confounded" in w for w in calibrate(_campaign(n=20).sessions, BOTH).warnings)
    one = calibrate(_campaign(conditions=conditions, n=20).sessions, CalibrationOptions(terms=["thermal"]))
    assert any("unmodelled gravity effect would be taken for the thermal term" in w for w in one.warnings)


def test_result_with_conditions_round_trips(paper):
    r = calibrate(_campaign(n=20).sessions, BOTH)
    doc = r.to_dict()
    assert doc["conditions"]["terms"] == ["gravity", "thermal"]
    assert [s["n_samples"] for s in doc["sessions"]] == [20] * 4
    back = CalibrationResult.from_dict(doc)
    assert back.layout == r.layout and back.n_params == 60
    np.testing.assert_array_equal(back.condition_terms.gravity, r.condition_terms.gravity)
    np.testing.assert_allclose(back.conditions.reference, [55.75, 12.5])


def _held_out_errors(result, campaign):
    errors = []
    for session, poses in zip(campaign.held_out, campaign.held_out_poses, strict=True):
        terms = result.condition_terms
        errors.append(
            commanded_pose_errors_at(
                result.model, terms, campaign.truth, campaign.true_terms, poses, session.conditions
            )[0]
        )
    return np.concatenate(errors)


def test_protocol_targets_with_both_terms():
    """Held-out <= 1.3x calibrated conditions, >= 3x better than static, predicted/actual in [0.8, 1.25]."""
    ratios_cal, ratios_static, predicted, actual = [], [], [], []
    for seed in range(4):
        c = _campaign(seed=seed)
        with_terms, static = calibrate(c.sessions, BOTH), calibrate(c.sessions)
        assert with_terms.converged and with_terms.conditions.terms == ("gravity", "thermal")
        assert all(t.supported for t in with_terms.conditions.tests)
        held = _held_out_errors(with_terms, c)
        poses = latin_hypercube_poses(
            c.truth.workspace or get_preset("paper").workspace, c.truth.home_pose, 60, 1.0, np.random.default_rng(seed)
        )
        at_cal = np.concatenate(
            [
                commanded_pose_errors_at(
                    with_terms.model, with_terms.condition_terms, c.truth, c.true_terms, poses, np.array(k)
                )[0]
                for k in PROTOCOL
            ]
        )
        ratios_cal.append(held.mean() / at_cal.mean())
        ratios_static.append(_held_out_errors(static, c).mean() / held.mean())
        for session, p in zip(c.held_out, c.held_out_poses, strict=True):
            predicted.append(with_terms.predicted_squared_errors_at(p, session.conditions)[0])
        actual.append(held**2)
    assert np.mean(ratios_cal) <= 1.3, ratios_cal
    assert np.min(ratios_static) >= 3.0, ratios_static
    ratio = np.sqrt(np.mean(np.concatenate(predicted)) / np.mean(np.concatenate(actual)))
    assert 0.8 <= ratio <= 1.25, ratio


def test_terms_absent_from_the_truth_are_unsupported_and_cost_little():
    supported, costs = [], []
    for seed in range(20):
        c = _campaign(seed=100 + seed, terms=())
        asked, static = calibrate(c.sessions, BOTH), calibrate(c.sessions)
        supported.append([t.supported for t in asked.conditions.tests])
        costs.append(_held_out_errors(asked, c).mean() / _held_out_errors(static, c).mean())
    assert np.mean(supported, axis=0).max() <= 0.1, supported
    assert np.mean(costs) <= 1.10, costs


def test_unsupported_term_is_dropped_and_kept_on_request():
    c = _campaign(seed=3, terms=("gravity",))
    r = calibrate(c.sessions, BOTH)
    assert r.conditions.terms == ("gravity",) and r.conditions.dropped == ("thermal",)
    assert r.layout.terms == ("gravity",) and r.condition_terms.thermal is None
    assert any("do not support the thermal term" in w and "dropped" in w for w in r.warnings)
    kept = calibrate(c.sessions, BOTH.model_copy(update={"drop_unsupported_terms": False}))
    assert kept.layout.terms == ("gravity", "thermal") and not kept.conditions.test("thermal").supported


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_large_stroke_tracker_rig_recovers_terms_and_per_session_tracker_poses(seed):
    """Another geometry (not the paper's), tracker frame, each session's tracker placed anew."""
    c = _campaign(seed=seed, preset="large-stroke", n=30)
    placements = [np.array([2500.0, 300.0 * k, 800.0, 0.05 * k, 0.02, 1.0 + 0.1 * k]) for k in range(4)]
    Y = pose_matrix(np.array([10.0, -5.0, 40.0, 0.0, 0.0, 0.1]))
    moved = [
        replace(s, poses=matrix_pose(invert(pose_matrix(x)) @ pose_matrix(s.poses) @ Y), frame="tracker")
        for s, x in zip(c.sessions, placements, strict=True)
    ]
    r = calibrate(moved, BOTH)
    assert r.converged and r.conditions.terms == ("gravity", "thermal")
    from kinematics.rotations import poses_deg_to_rad

    X = [pose_matrix(poses_deg_to_rad(np.array(s["base_T_tracker"]))) for s in r.sessions]
    truth = [pose_matrix(p) for p in placements]
    for k in range(1, 4):  # tracker k seen from tracker 0: free of the base frame's gauge
        relative = matrix_pose(invert(X[0]) @ X[k])
        expected = matrix_pose(invert(truth[0]) @ truth[k])
        # 0.02 mm without terms; with them a re-placed tracker absorbs part of each session's condition
        # signature (docs/conditions.md): at most the pose change the true terms' leg changes between the
        # two sessions would cause, plus the noise's share
        # 0.02 mm without terms; with them a re-placed tracker absorbs part of each session's condition
        # signature (docs/conditions.md): per-leg changes between sessions of up to ~0.3 mm here (gravity
        # +-0.1 mm, thermal 1.2e-5 /K x 750 mm x up to 15 K), measured 0.09-0.34 mm and 1e-5-1.5e-4 rad
        np.testing.assert_allclose(relative[:3], expected[:3], atol=0.5)
        np.testing.assert_allclose(relative[3:], expected[3:], atol=2.5e-4)
    sigma = r.std[r.layout.term_indices("thermal")]
    error = np.abs(r.condition_terms.thermal - c.true_terms.thermal)
    assert np.all(error < 4 * sigma) and np.all(sigma < 0.25 * 1.2e-5), (error, sigma)


def test_library_ik_at_conditions_matches_the_model_definition(paper, rng):
    from kinematics.inverse import leg_lengths_at

    r = calibrate(_campaign(n=20).sessions, BOTH)
    poses = latin_hypercube_poses(paper.workspace, paper.geometry.home_pose, 4, 1.0, rng)
    terms = r.condition_terms
    at_ref = leg_lengths_at(r.model, poses, terms)
    np.testing.assert_allclose(at_ref, leg_lengths(r.model, poses), atol=1e-12)
    cold = leg_lengths_at(r.model, poses, terms, np.array([10.0, -5.0]))
    # the definition: |L| (1 - alpha dT) - offset - a dcos - b dsin, with |L| the model's geometric length
    norm = r.model.length_offsets + leg_lengths(r.model, poses)
    f = condition_features(np.array([[10.0, -5.0]]), terms.reference)[0]
    expected = (
        norm * (1 - terms.thermal * f[2])
        - r.model.length_offsets
        - terms.gravity[:, 0] * f[0]
        - terms.gravity[:, 1] * f[1]
    )
    np.testing.assert_allclose(cold, expected, atol=1e-9)
    assert terms.extrapolated(np.array([10.0, -5.0])) and not terms.extrapolated(np.array([30.0, 12.0]))


@pytest.mark.parametrize("seed", [9, 10, 11])
def test_tracker_kept_in_place_identifies_the_terms_a_moved_one_hardly_does(seed):
    """Per session, a per-leg length change is nearly a rigid motion of the tracker (paper workspace)."""
    from factors.result.registration import reregister

    c = _campaign(seed=seed, n=30)
    Y = pose_matrix(np.array([5.0, 2.0, 30.0, 0.0, 0.0, 0.2]))

    def seen_from(s, x):
        return replace(s, poses=matrix_pose(invert(pose_matrix(x)) @ pose_matrix(s.poses) @ Y), frame="tracker")

    moved = [seen_from(s, np.array([1500.0, 100.0 * k, 300.0, 0.1, 0.0, 0.2 * k])) for k, s in enumerate(c.sessions)]
    per_session = calibrate(moved, BOTH)
    lr_moved = {t.term: t.lr_statistic for t in per_session.conditions.tests}
    assert any("share_base_T_tracker" in w for w in per_session.warnings) and per_session.conditions.dropped
    in_place = [seen_from(s, np.array([1500.0, 0.0, 300.0, 0.1, 0.0, 0.2])) for s in c.sessions]
    shared = calibrate(in_place, BOTH.model_copy(update={"share_base_T_tracker": True}))
    assert shared.conditions.terms == ("gravity", "thermal") and len(shared.sessions) == 4
    lr_shared = {t.term: t.lr_statistic for t in shared.conditions.tests}
    assert all(lr_shared[t] > 10 * lr_moved[t] for t in lr_shared), (lr_shared, lr_moved)
    assert not any("share_base_T_tracker" in w for w in shared.warnings)
    # a held-out session from a new tracker position registers with the model (and its terms) fixed:
    # the new tracker pose relative to the calibrated one (free of the gauge) is recovered
    X_new = np.array([1400.0, -200.0, 350.0, 0.0, 0.1, -0.3])
    held = seen_from(c.held_out[0], X_new)
    truth = matrix_pose(invert(pose_matrix(np.array([1500.0, 0.0, 300.0, 0.1, 0.0, 0.2]))) @ pose_matrix(X_new))

    def relative_error(session):
        fit = reregister(shared, session)
        est = matrix_pose(invert(shared.registration.base_T_tracker) @ fit.registration.base_T_tracker)
        return np.abs(est - truth)

    error = relative_error(held)
    # 30 poses at 0.0167 mm / 0.00167 deg: the tracker's relative pose is known to ~0.005 mm and ~5e-6 rad
    # (measured 0.009-0.019 mm, 4e-6-1.7e-5 rad over seeds 9-11); 0.05 mm and 5e-5 rad are ~10 sigma
    assert error[:3].max() < 0.05 and error[3:].max() < 5e-5, error
    # without conditions the session is taken at the reference conditions: the terms' effect at
    # (30 deg, 12 C) then lands in the registration, beyond what its own uncertainty explains
    without = relative_error(replace(held, conditions=None))
    assert without[:3].max() > 1.5 * error[:3].max(), (without, error)


def test_sessions_declaring_different_noise_are_warned_about():
    c = _campaign(n=20)
    sessions = [
        c.sessions[0],
        replace(c.sessions[1], noise=replace(c.sessions[1].noise, position_mm=0.05)),
        *c.sessions[2:],
    ]
    r = calibrate(sessions, BOTH)
    assert any("sessions[1] declares other noise" in w for w in r.warnings)
    assert not any("declares other noise" in w for w in calibrate(c.sessions, BOTH).warnings)


def test_simulated_commands_stay_inside_the_declared_stroke_at_every_condition():
    rig = get_preset("large-stroke").geometry
    c = _campaign(seed=4, preset="large-stroke", n=40, conditions=((0.0, -30.0), (90.0, 45.0), (45.0, 10.0)))
    low, high = rig.stroke_mm[:, 0], rig.stroke_mm[:, 1]
    for s in (*c.sessions, *c.held_out):
        assert np.all((s.leg_lengths >= low) & (s.leg_lengths <= high))


def test_one_session_with_per_sample_conditions_is_the_same_calibration(paper):
    """A night of measurements in one file, conditions per sample, equals the sessions uploaded apart."""
    c = _campaign(seed=6, n=25)
    one = Session.from_dict(combine_sessions(c.sessions).to_dict())  # per-sample conditions in the document
    assert one.session_index is None and "conditions" in one.to_dict()["samples"][0]
    a, b = calibrate(c.sessions, BOTH), calibrate(one, BOTH)
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-9)
    assert a.conditions.terms == b.conditions.terms and b.sessions is None


def test_drift_between_models_with_terms_needs_the_same_reference_conditions():
    from factors.drift.compare import compare

    c = _campaign(seed=12, n=25)
    truth_again = simulate_conditions_campaign(  # the same machine measured again at other conditions
        get_preset("paper").geometry,
        get_preset("paper").workspace,
        noise_for_level("mid"),
        ((25.0, 12.0), (50.0, 2.0), (75.0, 18.0), (85.0, 8.0)),
        n_samples=25,
        seed=13,
        true_parameters=c.true_parameters,
        true_terms=c.true_terms,
    )
    a, b = calibrate(c.sessions, BOTH), calibrate(truth_again.sessions, BOTH)
    with pytest.raises(InputError, match="different reference conditions"):
        compare(a, b)
    fixed = CalibrationOptions.from_dict(
        {"terms": ["gravity", "thermal"], "reference_conditions": {"elevation_deg": 45.0, "temperature_c": 10.0}}
    )
    a, b = calibrate(c.sessions, fixed), calibrate(truth_again.sessions, fixed)
    np.testing.assert_allclose(b.conditions.reference, [45.0, 10.0])
    drift = compare(a, b)
    assert not drift.changed, drift.verdict  # the same machine at the same reference: no drift (p > 5 %)


def test_tracker_frame_poses_at_the_workspace_edge_are_not_refused():
    """The workspace check of tracker-frame data uses the commanded poses, not the hand-eye start's
    mapping (off by up to a degree): 4 x 30 poses reaching the +-5 deg limit calibrate (regression)."""
    c = _campaign(seed=2000, n=30)
    X = pose_matrix(np.array([1500.0, 0.0, 300.0, 0.1, 0.0, 0.2]))
    Y = pose_matrix(np.array([5.0, 2.0, 30.0, 0.0, 0.0, 0.2]))
    seen = [replace(s, poses=matrix_pose(invert(X) @ pose_matrix(s.poses) @ Y), frame="tracker") for s in c.sessions]
    assert max(np.abs(np.rad2deg(s.poses[:, 4])).max() for s in c.sessions) > 4.9  # at the edge
    r = calibrate(seen, BOTH.model_copy(update={"share_base_T_tracker": True}))
    assert r.converged and r.conditions.terms == ("gravity", "thermal")
    tilted = c.sessions[0].poses * [1, 1, 1, 3, 3, 3]  # +-15 deg: beyond the declared +-5 deg
    beyond = replace(
        seen[0], leg_lengths=leg_lengths(c.truth, tilted), poses=matrix_pose(invert(X) @ pose_matrix(tilted) @ Y)
    )
    with pytest.raises(InputError, match="workspace"):  # what the legs command outside it still is refused
        calibrate([beyond, *seen[1:]], BOTH.model_copy(update={"share_base_T_tracker": True}))
