import json
from dataclasses import replace

import numpy as np
import pytest

from factors.solve.pipeline import CalibrationOptions, calibrate
from kinematics.errors import InputError
from kinematics.geometry import Workspace
from kinematics.inverse import leg_lengths
from kinematics.session import Session
from kinematics.simulate import noise_for_level, simulate_campaign


def _campaign(paper, **kw):
    kw.setdefault("noise", noise_for_level("mid", 3))
    return simulate_campaign(paper.geometry, paper.workspace, **kw)


def _noise_free(c):
    return replace(c.session, poses=c.calibration_poses)


@pytest.mark.parametrize("method", ["robust", "huber", "least-squares"])
def test_noise_free_data_recovers_truth(paper, method):
    c = _campaign(paper, seed=11)
    r = calibrate(_noise_free(c), CalibrationOptions(method=method, prior_sigma_mm=None))
    assert r.converged
    assert np.abs(r.theta - c.true_parameters).max() < 1e-6


def test_noise_free_with_default_prior_has_exactly_the_predicted_bias(paper):
    from kinematics.metrics import commanded_pose_errors

    c = _campaign(paper, seed=11)
    session = _noise_free(c)
    r = calibrate(session, CalibrationOptions(estimate_noise=False))  # the declared noise weighs the prior
    # the 10 mm prior pulls towards zero by -(F + P)^-1 P theta (up to 0.015 mm
    # along the weakest directions), and by nothing else
    from tests.factors.solve.test_leg_factor import Graph

    _, J = Graph(session).linearize(c.true_parameters)
    F = J.reshape(-1, 42).T @ J.reshape(-1, 42)
    P = np.eye(42) / 10.0**2
    predicted = -np.linalg.solve(F + P, P @ c.true_parameters)
    np.testing.assert_allclose(r.theta - c.true_parameters, predicted, atol=1e-6)
    # those directions hardly move the platform
    pos, _ = commanded_pose_errors(r.model, c.truth, c.validation_poses)
    assert pos.max() < 1e-3


def test_result_document_shape(paper):
    c = _campaign(paper, seed=2)
    r = calibrate(c.session)
    doc = json.loads(json.dumps(r.to_dict()))
    assert [p["name"] for p in doc["parameters"]][:4] == ["dp1x", "dp1y", "dp1z", "dl1"]
    cov = np.array(doc["covariance"])
    assert cov.shape == (42, 42)
    np.testing.assert_allclose(cov, cov.T, atol=1e-15)
    assert np.linalg.eigvalsh(cov).min() > 0
    assert doc["identifiability"]["rank"] == 42
    assert len(doc["samples"]) == 50 and {"index", "weight", "outlier", "residual_mm"} <= set(doc["samples"][0])
    assert doc["converged"] is True and doc["software"]["name"] == "subcal"
    assert 0.5 < doc["variance_factor"] < 2.0
    # the calibrated model commands the truth's legs
    model_legs = leg_lengths(r.model, c.calibration_poses)
    assert np.abs(model_legs - c.session.leg_lengths).max() < 0.05


def test_covariance_is_the_inverse_information_of_the_kept_components(paper):
    c = _campaign(paper, seed=4)
    r = calibrate(c.session)
    from tests.factors.solve.test_leg_factor import Graph

    cal = Graph(replace(c.session, noise=r.noise.estimated))  # the noise the calibration used
    _, J = cal.linearize(r.theta)
    A = (J * np.sqrt(r.weights)[:, :, None]).reshape(-1, 42)
    info = A.T @ A + np.eye(42) / 10.0**2
    np.testing.assert_allclose(r.covariance, np.linalg.inv(info), rtol=1e-6, atol=1e-12)


def test_impulses_are_rejected_component_by_component(paper):
    c = _campaign(paper, n_samples=80, seed=5)
    r = calibrate(c.session)
    rejected = r.weights == 0.0
    # every 30-sigma impulse is caught; clean components are almost never lost
    assert np.all(rejected[c.calibration_impulses])
    assert rejected[~c.calibration_impulses].mean() < 0.01
    flagged = {s["index"] for s in r.sample_reports() if s["outlier"]}
    assert flagged == set(np.flatnonzero(c.calibration_impulses.any(axis=1)))


def test_all_samples_at_one_pose_warns_and_keeps_going(paper):
    c = _campaign(paper, seed=6)
    s = c.session
    one = Session(s.geometry, s.noise, np.repeat(s.leg_lengths[:1], 20, 0), np.repeat(s.poses[:1], 20, 0))
    r = calibrate(one)
    assert r.identifiability["rank"] == 6
    assert any("one pose" in w for w in r.warnings)
    assert any("priors alone" in w for w in r.warnings)
    assert np.all(np.isfinite(r.covariance))
    # the structure tests skip what constant residuals cannot answer: no test reports a p-value of NaN
    assert all(np.isfinite(t["p_value"]) for t in r.accuracy.tests)


def test_rank_deficient_without_priors_is_an_error(paper):
    c = _campaign(paper, seed=6)
    s = c.session
    one = Session(s.geometry, s.noise, np.repeat(s.leg_lengths[:1], 20, 0), np.repeat(s.poses[:1], 20, 0))
    with pytest.raises(InputError, match="identifies only 6 of 42"):
        calibrate(one, CalibrationOptions(prior_sigma_mm=None))


def test_too_few_samples_states_the_minimum(paper):
    c = _campaign(paper, n_samples=6, seed=7)
    with pytest.raises(InputError, match="at least 9") as info:  # 42 unknowns and 10 redundant: 52 equations
        calibrate(c.session)
    assert info.value.field == "samples"


@pytest.mark.parametrize(
    ("transform", "hint"),
    [
        (lambda q: np.c_[q[:, :3] / 1000.0, q[:, 3:]], "metres"),  # positions in metres
        (lambda q: np.c_[q[:, :3], np.deg2rad(q[:, 3:])], "radians"),  # rad given as deg, read as deg
        (lambda q: q + np.r_[0, 0, 100.0, 0, 0, 0], "outside the declared workspace"),  # another frame's origin
    ],
)
def test_unit_mistakes_are_detected(paper, transform, hint):
    c = _campaign(paper, seed=8)
    bad = replace(c.session, poses=transform(c.session.poses))
    with pytest.raises(InputError, match=hint):
        calibrate(bad)


def test_lm_non_convergence_is_reported(paper):
    c = _campaign(paper, seed=9)
    r = calibrate(c.session, CalibrationOptions(method="least-squares", max_iterations=1))
    assert r.converged is False
    assert any("did not converge" in w for w in r.warnings)


def test_options_are_validated():
    with pytest.raises(InputError, match=r"options\.method"):
        CalibrationOptions.from_dict({"method": "magic"})
    with pytest.raises(InputError, match="prior_sigma_mm"):
        CalibrationOptions.from_dict({"prior_sigma_mm": -1})
    with pytest.raises(InputError, match="unknown fields"):
        CalibrationOptions.from_dict({"colour": 1})


def test_leg_encoder_noise_is_accepted(paper):
    c = _campaign(paper, seed=10)
    s = replace(c.session, noise=replace(c.session.noise, leg_length_mm=0.005))
    r = calibrate(s)
    assert r.converged and r.identifiability["rank"] == 42


def test_legs_outside_the_declared_stroke_name_sample_leg_and_limit(paper):
    c = _campaign(paper, seed=12)
    legs = c.session.leg_lengths.copy()
    legs[4, 2] = 5000.0
    stroked = replace(c.session, geometry=replace(paper.geometry, stroke_mm=[500.0, 800.0]), leg_lengths=legs)
    with pytest.raises(InputError, match=r"leg 3 is 5000.000 mm, outside its declared stroke \[500, 800\]") as info:
        calibrate(stroked)
    assert info.value.field == "samples[4].leg_lengths[2]"
    # without a declared stroke the leg is not impossible: the sample is rejected as an outlier instead
    r = calibrate(replace(c.session, leg_lengths=legs))
    assert r.converged and r.weights[4].sum() < 6 and r.weights.mean() > 0.9


def test_poor_nominal_fit_is_a_warning_with_a_frame_hint(paper):
    """Poses in another frame (a rigid transform away) on a geometry without a declared workspace."""
    from kinematics.transforms import matrix_pose, pose_matrix

    c = _campaign(paper, seed=8)
    free = replace(paper.geometry, workspace=None)
    moved = pose_matrix(np.r_[40.0, -30.0, 120.0, 0.0, 0.0, np.deg2rad(2.0)]) @ pose_matrix(c.session.poses)
    r = calibrate(replace(c.session, geometry=free, poses=matrix_pose(moved)))
    assert any('"frame": "tracker"' in w for w in r.warnings), r.warnings


def test_pose_far_outside_the_workspace_names_the_sample(paper):
    c = _campaign(paper, seed=12)
    poses = c.session.poses.copy()
    poses[7, 2] = 0.0  # z given relative to home instead of absolute
    with pytest.raises(InputError, match="through the base") as info:
        calibrate(replace(c.session, poses=poses))
    assert info.value.field == "samples[7].pose"
    poses[7, 2] = 564.124 + 80.0  # inside any plausible box, outside the declared +-50 mm
    with pytest.raises(InputError, match=r"z is \+8\d\.\d+ mm from home, outside the declared workspace") as info:
        calibrate(replace(c.session, poses=poses))
    assert info.value.field == "samples[7].pose"


def test_duplicate_samples_warn(paper):
    c = _campaign(paper, seed=13)
    s = c.session
    doubled = Session(
        s.geometry, s.noise, np.vstack([s.leg_lengths, s.leg_lengths[:5]]), np.vstack([s.poses, s.poses[:5]])
    )
    r = calibrate(doubled)
    assert any("5 duplicate poses" in w for w in r.warnings)


def test_tiny_angle_span_warns_about_radians(paper):
    c = simulate_campaign(
        paper.geometry,
        Workspace((50.0, 50.0, 50.0), (0.03, 0.03, 0.03)),
        noise_for_level("mid"),
        seed=14,
        impulse_probability=0.0,
    )
    r = calibrate(c.session)
    assert any("radians" in w for w in r.warnings)


def _with_scale_errors(paper, seed, n_samples=80, ds_range=5e-4):
    from kinematics.inverse import leg_lengths

    c = _campaign(paper, seed=seed, n_samples=n_samples)
    rng = np.random.default_rng(seed)
    theta = np.c_[c.true_parameters.reshape(6, 7), rng.uniform(-ds_range, ds_range, 6)].reshape(-1)
    truth = paper.geometry.with_parameters(theta)
    return c, theta, truth, replace(c.session, leg_lengths=leg_lengths(truth, c.calibration_poses))


def test_48_parameter_model_recovers_scale_errors_exactly(paper):
    c, theta, _, session = _with_scale_errors(paper, 31)
    r = calibrate(
        replace(session, poses=c.calibration_poses), CalibrationOptions(scale_factors=True, prior_sigma_mm=None)
    )
    assert r.converged and r.identifiability["rank"] == 48
    assert np.abs(r.theta - theta).max() < 1e-6


def test_48_parameter_model_result_and_accuracy(paper):
    from kinematics.metrics import commanded_pose_errors

    err42, err48 = [], []
    for seed in (32, 33, 34):
        c, _, truth, session = _with_scale_errors(paper, seed)
        r48 = calibrate(session, CalibrationOptions(scale_factors=True))
        r42 = calibrate(session)
        err48.append(commanded_pose_errors(r48.model, truth, c.validation_poses)[0].mean())
        err42.append(commanded_pose_errors(r42.model, truth, c.validation_poses)[0].mean())
    doc = r48.to_dict()
    assert [p["name"] for p in doc["parameters"]][:8] == ["dp1x", "dp1y", "dp1z", "dl1", "db1x", "db1y", "db1z", "ds1"]
    cov = np.array(doc["covariance"])
    assert cov.shape == (48, 48) and np.linalg.eigvalsh(cov).min() > 0
    assert len(doc["model"]["length_scales"]) == 6
    # scale errors of +-5e-4 (0.3 mm over a 657 mm leg) are what the 42-parameter model cannot absorb
    assert np.mean(err48) < 0.8 * np.mean(err42)


def test_robust_constants_are_the_chi_quantiles_they_claim():
    from scipy.stats import chi2

    from factors.solve.robust import HUBER_6D_K, OUTLIER_NORM_6D

    assert float(np.sqrt(chi2.ppf(0.95, 6))) == HUBER_6D_K
    assert float(np.sqrt(chi2.ppf(0.999, 6))) == OUTLIER_NORM_6D
