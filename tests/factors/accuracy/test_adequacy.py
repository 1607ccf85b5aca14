"""The accuracy block: cross-validation, structure tests, the mismatch simulator and the claim they make.

Truths of our own simulator (kinematics/simulate_mismatch.py), never of the estimator's code path; the figures
over many seeds are in BENCHMARKS.md "adequacy" (``subcal bench adequacy``). Seeded; tolerances explicit.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from factors.accuracy.cross_validation import fold_refit
from factors.accuracy.structure_tests import candidate_effects, score_test
from factors.options import CalibrationOptions
from factors.problem.linearized import Linearized
from factors.result.document import CalibrationResult
from factors.solve import pipeline
from factors.solve.gauss_newton import Loss, solve
from kinematics.campaign import combine_sessions, session_slices
from kinematics.condition_plan import condition_plan
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_vectors
from kinematics.jacobians import dl_dq
from kinematics.rotations import rpy_to_matrix
from kinematics.session import Session
from kinematics.simulate import noise_for_level
from kinematics.simulate_mismatch import draw_truth, held_out_errors, simulate_mismatch_campaign
from kinematics.statics import STANDARD_GRAVITY, leg_forces, load_basis, payload_wrench

PAPER = PRESETS["paper"]
FOUR = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))
SIX = (*FOUR, (30.0, 18.0), (60.0, 8.0))
TERMS = CalibrationOptions(terms=["gravity", "thermal"])


def campaign(kind: str, seed: int, conditions=SIX, preset: str = "paper", size=None):
    p = PRESETS[preset]
    single = len(conditions) == 1
    return simulate_mismatch_campaign(
        p.geometry,
        p.workspace,
        noise_for_level("mid"),
        draw_truth(p.geometry, kind, seed, size),
        conditions,
        n_samples=50 if single else 30,
        held_out_conditions=conditions if single else ((30.0, 12.0), (60.0, 18.0)),
        seed=seed,
    )


def calibrated(c, options=TERMS):
    sessions = c.sessions[0] if len(c.sessions) == 1 else c.sessions
    return pipeline.calibrate(sessions, options if len(c.sessions) > 1 else CalibrationOptions())


def linearized(sessions, options=TERMS) -> Linearized:
    session = combine_sessions(sessions)
    result, fit = pipeline._calibrate(session, options, options.terms, [])
    return fit.linearize(result.variance_factor)


# --- the statics ------------------------------------------------------------------------------------------------


def test_leg_forces_balance_the_wrench_by_virtual_work():
    """Independent of the solve: for a small pose change the legs' work balances the wrench's (dl_dq and a finite
    difference of the rotation, not the statics' own matrix)."""
    g = PAPER.geometry
    rng = np.random.default_rng(3)
    pose = g.home_pose + np.r_[rng.uniform(-30, 30, 3), np.deg2rad(rng.uniform(-4, 4, 3))]
    wrench = np.r_[rng.normal(size=3) * 100.0, rng.normal(size=3) * 1e4]  # N, N mm
    f = leg_forces(g, pose[None], wrench)[0]
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = 1e-6
        dl = dl_dq(g, pose[None])[0] @ dq
        R0, R1 = rpy_to_matrix(pose[None, 3:])[0], rpy_to_matrix((pose + dq)[None, 3:])[0]
        W = (R1 @ R0.T - R0 @ R1.T) / 2.0  # [omega]x to first order
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        work = f @ dl + wrench[:3] @ dq[:3] + wrench[3:] @ omega
        assert abs(work) < 1e-9 * (np.abs(f).sum() * 1e-6 + 1.0)


def test_leg_forces_sum_to_the_weight():
    """A weight at the platform origin: the legs' axial forces along their unit vectors sum to it."""
    g = PAPER.geometry
    q = g.home_pose[None]
    w = payload_wrench(q, 90.0, 100.0, np.zeros(3))
    f = leg_forces(g, q, w)[0]
    L = leg_vectors(g, q)[0]
    u = L / np.linalg.norm(L, axis=1, keepdims=True)
    np.testing.assert_allclose(f @ u, -w[0, :3], atol=1e-9)
    assert np.all(f > 0)  # at zenith the weight pushes the platform onto its legs: every leg in compression


def test_load_basis_is_linear_in_the_payload():
    g = PAPER.geometry
    rng = np.random.default_rng(1)
    q = g.home_pose + np.c_[rng.uniform(-20, 20, (5, 3)), np.deg2rad(rng.uniform(-3, 3, (5, 3)))]
    el = rng.uniform(10, 90, 5)
    mass, com = 80.0, np.array([30.0, -20.0, 300.0])
    direct = leg_forces(g, q, payload_wrench(q, el, mass, com))
    basis = load_basis(g, q, el) @ (mass * STANDARD_GRAVITY * np.r_[1.0, com])
    np.testing.assert_allclose(basis, direct, rtol=1e-9, atol=1e-9)


# --- the machinery ----------------------------------------------------------------------------------------------


def test_one_step_refit_is_the_iterated_refit():
    """Leaving a session out: the Gauss-Newton step from the solution predicts its residuals as an iterated refit
    with the session's weights zeroed does (to 1 % of a noise sigma)."""
    c = campaign("control", 0)
    lin = linearized(c.sessions)
    rows = session_slices(lin.problem.session)[2]
    free, delta, _ = fold_refit(lin, rows)
    predicted = lin.e[rows] + lin.A[rows][:, :, free] @ delta
    weights = lin.w.copy()
    weights[rows] = 0.0
    refit = solve(lin.problem, lin.state, Loss("fixed", weights=weights), max_linearizations=20)
    assert refit.termination.converged
    iterated = lin.problem.whitened(refit.state)[rows]
    assert np.abs(predicted - iterated).max() < 0.01
    assert np.abs(lin.e[rows] - iterated).max() > 0.05  # the refit moved: the comparison could fail


def test_score_statistic_is_the_augmented_fits_reduction():
    """The efficient-information formula against the augmented normal equations solved directly."""
    c = campaign("statics", 1)
    lin = linearized(c.sessions)
    d = candidate_effects(lin)["height_gravity"]
    X = np.einsum("nij,njq->niq", lin.problem.W, d)
    test = score_test(lin, "height_gravity", X)
    sw = np.sqrt(lin.w)
    A = (sw[:, :, None] * lin.A).reshape(-1, lin.A.shape[2])
    Xw = (sw[:, :, None] * X).reshape(-1, X.shape[2])
    e = (sw * lin.e).reshape(-1)
    H_aug = np.block([[lin.H, A.T @ Xw], [Xw.T @ A, Xw.T @ Xw]])
    g_aug = np.r_[lin.g, Xw.T @ e]
    reduction = g_aug @ np.linalg.solve(H_aug, g_aug) - lin.g @ np.linalg.solve(lin.H, lin.g)
    assert test.dof == X.shape[2]
    np.testing.assert_allclose(test.statistic * lin.s2, reduction, rtol=1e-6)


def test_the_checks_leave_the_estimate_unchanged():
    c = campaign("control", 2)
    session = combine_sessions(c.sessions)
    before, _ = pipeline._calibrate(session, TERMS, TERMS.terms, [])
    after = pipeline.calibrate(c.sessions, TERMS)
    np.testing.assert_array_equal(before.theta, after.theta)
    np.testing.assert_array_equal(before.covariance, after.covariance)


# --- the claim --------------------------------------------------------------------------------------------------


def test_control_is_adequate_and_its_claim_holds():
    ratios = []
    for seed in range(3):
        c = campaign("control", seed)
        r = calibrated(c)
        a = r.accuracy
        assert a.model_adequate is True, a.reasons
        assert a.predicted_position_mm == pytest.approx(a.covariance_position_mm)
        assert a.cross_validation is not None and a.cross_validation["basis"] == "leave-one-session-out"
        ratios.append(a.predicted_position_mm / held_out_errors(c, r.model, r.condition_terms)[0].mean())
    assert 0.8 <= np.mean(ratios) <= 1.25, ratios


def test_statics_is_named_and_the_claim_widened():
    c = campaign("statics", 0)
    r = calibrated(c)
    a = r.accuracy
    actual = held_out_errors(c, r.model, r.condition_terms)[0].mean()
    fired = {t["name"] for t in a.tests if t["significant"]}
    assert a.model_adequate is False and fired & {"leg_load", "height_gravity"}
    assert any("statics" in reason or "gravity" in reason for reason in a.reasons)
    assert a.predicted_position_mm > 2 * a.covariance_position_mm
    assert 0.7 <= a.predicted_position_mm / actual <= 1.5
    assert r.usable and any("adequacy checks found" in w for w in r.warnings)  # no required accuracy: a warning
    strict = calibrated(c, TERMS.model_copy(update={"required_accuracy_mm": 0.5 * a.predicted_position_mm}))
    assert not strict.usable and any("exceeds the required" in reason for reason in strict.quality.reasons)
    loose = calibrated(c, TERMS.model_copy(update={"required_accuracy_mm": 2 * a.predicted_position_mm}))
    assert loose.usable


def test_four_sessions_leave_no_redundancy_and_say_so():
    r = calibrated(campaign("control", 0, FOUR))
    assert r.accuracy.cross_validation is None
    assert any("no redundancy for session effects" in reason for reason in r.accuracy.reasons)
    assert any("no redundancy for session effects" in w for w in r.warnings)


def test_drift_during_a_session_is_flagged_white_noise_is_not():
    drift = calibrated(campaign("drift", 0, ((45.0, 10.0),)))
    fired = {t["name"] for t in drift.accuracy.tests if t["significant"]}
    assert drift.accuracy.model_adequate is False and "sample_order_trend" in fired
    assert drift.accuracy.cross_validation["basis"] == "k-fold in sample order"
    white = calibrated(campaign("control", 0, ((45.0, 10.0),)))
    assert white.accuracy.model_adequate is True


def test_a_declared_tracker_scale_enters_the_prediction():
    c = campaign("tracker_scale", 0, size=5e-5)
    plain = calibrated(c)
    declared = replace(c, sessions=[replace(s, tracker_scale_ppm=50.0) for s in c.sessions])
    r = calibrated(declared)
    actual = held_out_errors(c, r.model, r.condition_terms)[0].mean()
    assert plain.accuracy.predicted_position_mm / actual < 0.4  # self-calibration cannot see it
    unseen = r.accuracy.unseen
    assert unseen["position_mm"] == pytest.approx(50e-6 * unseen["mean_distance_from_tracker_mm"])
    assert 0.7 <= r.accuracy.predicted_position_mm / actual <= 1.5


def test_session_declarations_round_trip_and_are_checked():
    s = campaign("control", 0, ((45.0, 10.0),)).sessions[0]
    doc = replace(s, tracker_scale_ppm=20.0, tracker_drift_mm=0.01).to_dict()
    back = Session.from_dict(doc)
    assert (back.tracker_scale_ppm, back.tracker_drift_mm) == (20.0, 0.01)
    with pytest.raises(InputError) as err:
        Session.from_dict({**doc, "tracker_scale_ppm": -1})
    assert err.value.field == "tracker_scale_ppm" and "ppm" in err.value.message


def test_accuracy_block_round_trips_through_the_result_document():
    r = calibrated(campaign("statics", 0))
    back = CalibrationResult.from_dict(r.to_dict())
    assert back.accuracy.to_dict() == r.accuracy.to_dict()


def test_a_tracker_frame_claim_is_modulo_reframing():
    """A tracker-frame calibration's predicted error is that of the machine, not of its gauge frames (1.3 mm)."""
    from benchmarks.verdicts import simulated_session

    session = simulated_session("paper", 0, frame="tracker")
    r = pipeline.calibrate(session)
    assert "re-framing" in r.accuracy.covariance_basis
    assert r.accuracy.predicted_position_mm < 0.05


def test_a_large_stroke_statics_truth_is_named():
    """A geometry that is not the paper's."""
    c = campaign("statics", 0, preset="large-stroke")
    a = calibrated(c).accuracy
    assert a.model_adequate is False
    assert {t["name"] for t in a.tests if t["significant"]} & {"leg_load", "height_gravity"}


# --- designs ----------------------------------------------------------------------------------------------------


def test_condition_plan_leaves_redundancy_and_decorrelates():
    plan = condition_plan(["gravity", "thermal"], (20, 88), (5, 20))
    assert plan["per_leg_functions"] == 4 and len(plan["calibration"]) == 6
    assert plan["temperature_explained_by_elevation"] < 0.1
    held = plan["held_out"]
    assert 20 < held["elevation_deg"] < 88 and 5 < held["temperature_c"] < 20
    assert held not in plan["calibration"]
    assert len(condition_plan(["gravity"])["calibration"]) == 5
    with pytest.raises(InputError) as err:
        condition_plan(["gravity"], (50, 20))
    assert err.value.field == "elevation_range_deg"


@pytest.mark.slow
def test_verdict_rates_over_seeds():
    """Control (6 sessions) adequate in >= 95 %, drift flagged in >= 90 %, white single sessions in <= 5 %."""
    control = [calibrated(campaign("control", 100 + s)).accuracy.model_adequate for s in range(20)]
    assert sum(v is True for v in control) >= 19
    drift = [calibrated(campaign("drift", 200 + s, ((45.0, 10.0),))).accuracy.model_adequate for s in range(20)]
    assert sum(v is False for v in drift) >= 18
    white = [calibrated(campaign("control", 300 + s, ((45.0, 10.0),))).accuracy.model_adequate for s in range(20)]
    assert sum(v is False for v in white) <= 1


@pytest.mark.parametrize(
    "options",
    [
        {"method": "huber"},
        {"method": "least-squares"},
        {"scale_factors": True},
        {"prior_sigma_mm": None},
        {"estimate_noise": False},
    ],
)
def test_every_method_and_layout_gets_an_accuracy_block(options):
    """The checks run after every kind of calibration (a failure there would fail the calibration)."""
    c = campaign("control", 3, ((45.0, 10.0),))
    r = pipeline.calibrate(c.sessions[0], CalibrationOptions(**options))
    a = r.accuracy
    assert a.model_adequate is True and a.cross_validation["basis"] == "k-fold in sample order"
    assert 0 < a.covariance_position_mm <= a.predicted_position_mm < 0.05


def test_too_few_samples_to_cross_validate_say_so():
    c = campaign("control", 3, ((45.0, 10.0),))
    r = pipeline.calibrate(
        replace(
            c.sessions[0],
            leg_lengths=c.sessions[0].leg_lengths[:9],
            poses=c.sessions[0].poses[:9],
            conditions=c.sessions[0].conditions[:9],
        )
    )
    assert r.accuracy.cross_validation is None
    assert any("too few for 5-fold cross-validation" in reason for reason in r.accuracy.reasons)
    assert r.accuracy.predicted_position_mm == pytest.approx(r.accuracy.covariance_position_mm)


def test_the_requirement_verdict_is_its_own_answer_and_old_documents_have_none():
    from factors.accuracy.block import Accuracy

    block = Accuracy.unchecked("nothing to check")
    assert block.against(0.01).requirement["meets"] is None  # no prediction: cannot tell
    predicted = replace(block, predicted_position_mm=0.0081)
    assert predicted.against(0.005).requirement == {
        "required_position_mm": 0.005,
        "meets": False,
        "statement": "does not meet the required 0.005 mm (predicted 0.0081)",
    }
    assert predicted.against(0.0081).requirement["meets"] is True  # at the requirement: met
    assert predicted.against(None).requirement is None
    old = predicted.to_dict()
    del old["requirement"]  # a Result stored by an earlier version
    assert Accuracy.from_dict(old).requirement is None
    assert Accuracy.from_dict(predicted.against(0.005).to_dict()) == predicted.against(0.005)
