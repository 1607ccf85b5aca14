"""Real rigs: a large-stroke hexapod (not the paper's geometry), a moved tracker, encoder counts, wrong noise.

The bound for tracker-frame data is the Cramer-Rao bound of the joint problem
(parameters, base_T_tracker, platform_T_target) on the gauge-invariant metric:
command accuracy as the tracker sees it.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from benchmarks.real_rig import (
    RIG_NOISE,
    counts_document,
    rig_tracker_campaign,
    tracker_bound,
    tracker_command_errors,
)
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.session import Noise, Session
from kinematics.simulate import add_measurement_noise, simulate_campaign
from kinematics.transforms import invert, matrix_pose, pose_matrix

RIG = PRESETS["large-stroke"]
NOISE = RIG_NOISE
_tracker_rig_campaign = rig_tracker_campaign
_counts_document = counts_document


def test_large_stroke_base_frame_poses_far_from_home_are_accepted():
    c = simulate_campaign(RIG.geometry, RIG.workspace, NOISE, n_samples=60, seed=3)
    offsets = np.linalg.norm(c.session.poses[:, :3] - RIG.geometry.home_pose[:3], axis=1)
    assert offsets.max() > 250.0 and np.rad2deg(np.abs(c.session.poses[:, 3:])).max() > 10.0
    r = calibrate(c.session)
    assert r.converged and r.usable, r.quality
    pos = np.array([e for e in leg_lengths(r.model, c.validation_poses).ravel()])  # commands exist
    assert np.all(np.isfinite(pos))


def test_large_stroke_tracker_campaign_with_counts_and_noise_declared_2x_reaches_the_bound():
    errors, bounds = [], []
    for seed in range(11, 23):  # 12 trials: one trial's error scatters by +-30 % about the bound
        c, truth, theta, X, Y, legs, measured = _tracker_rig_campaign(seed)
        declared = replace(NOISE, position_mm=2 * NOISE.position_mm, orientation_deg=2 * NOISE.orientation_deg)
        session = Session.from_dict(_counts_document(legs, measured, declared))
        np.testing.assert_allclose(session.leg_lengths, legs, atol=1e-6)  # counts converted back to mm
        r = calibrate(session)
        assert r.converged and r.usable, r.quality
        ratios = r.noise.ratios()
        assert 0.4 < ratios["position"] < 0.6 and 0.4 < ratios["orientation"] < 0.6, ratios
        X_est, Y_est = r.registration.base_T_tracker, r.registration.platform_T_target
        errors.append(tracker_command_errors(r.model, X_est, Y_est, truth, X, Y, c.validation_poses).mean())
        bounds.append(tracker_bound(theta, X, Y, legs, measured, c.validation_poses))
    assert np.mean(errors) <= 1.2 * np.mean(bounds), (errors, bounds)


def test_reregistration_of_a_moved_tracker():
    from factors.result.registration import reregister
    from factors.result.validation import validate_model
    from kinematics.errors import InputError

    c, truth, _, X, Y, legs, measured = _tracker_rig_campaign(21)
    r = calibrate(Session(RIG.geometry, NOISE, legs, measured, frame="tracker"))
    # another campaign: the tracker set up 200 mm and 2 deg elsewhere
    X2 = pose_matrix(np.r_[200.0, 80.0, -40.0, np.deg2rad([1.0, -2.0, 1.5])]) @ X
    targets = c.validation_poses
    M2 = invert(X2) @ pose_matrix(targets) @ Y
    day2_poses, _ = add_measurement_noise(matrix_pose(M2), NOISE, np.random.default_rng(5), 0.0)
    day2 = Session(RIG.geometry, NOISE, leg_lengths(truth, targets), day2_poses, frame="tracker")
    fit = reregister(r, day2)
    assert fit.leg_rms_before_mm > 20 * fit.leg_rms_after_mm
    # the tracker's move between the days is gauge-invariant: it is recovered (to the frame's own ~0.1 mm)
    moved = fit.registration.base_T_tracker @ invert(r.registration.base_T_tracker)
    xi = gtsam.Pose3.Logmap(gtsam.Pose3(X2 @ invert(X)).between(gtsam.Pose3(moved)))
    assert np.abs(xi[:3]).max() < 2e-4 and np.abs(xi[3:]).max() < 0.5, xi
    old = validate_model(r.model, r.nominal, day2, registration=r.registration)
    new = validate_model(r.model, r.nominal, day2, registration=fit.registration)
    assert new.model.position_mean_mm < 0.1 * old.model.position_mean_mm
    few = replace(day2, leg_lengths=day2.leg_lengths[:5], poses=day2.poses[:5])
    with pytest.raises(InputError, match="at least 6 poses"):
        reregister(r, few)


@pytest.mark.parametrize("preset", ["paper", "large-stroke"])
@pytest.mark.parametrize("seed", [3, 4, 5])
def test_small_angles_in_radians_are_refused_naming_the_unit(preset, seed):
    # radians written where degrees belong in a tenth of the workspace: the angles look like noise, and the
    # nominal's misfit is dominated by the parameter errors; centred per leg, the mistake still stands out
    rig = PRESETS[preset]
    c = simulate_campaign(rig.geometry, rig.workspace, Noise(0.0167, 0.00167), n_samples=30, scale=0.1, seed=seed)
    poses = c.session.poses.copy()
    poses[:, 3:] = np.deg2rad(poses[:, 3:])
    with pytest.raises(InputError, match="radians"):
        calibrate(replace(c.session, poses=poses))
    calibrate(c.session)  # the same session in degrees is accepted


def test_a_gate_override_keeps_the_reasons():
    paper = PRESETS["paper"]
    c = simulate_campaign(paper.geometry, paper.workspace, Noise(0.0167, 0.00167), n_samples=40, seed=3)
    rng = np.random.default_rng(3)
    poses = c.session.poses.copy()
    spoiled = rng.random(poses.shape) < 0.4  # 40 % of the components corrupted by 1 mm / 0.1 deg impulses
    poses += spoiled * rng.choice([-1.0, 1.0], poses.shape) * np.r_[1.0, 1.0, 1.0, np.deg2rad([0.1, 0.1, 0.1])]
    r = calibrate(replace(c.session, poses=poses))
    assert not r.usable and any("rejected as outliers" in reason for reason in r.quality.reasons), r.quality
    overridden = calibrate(replace(c.session, poses=poses), CalibrationOptions(quality_gate=False))
    assert overridden.usable and overridden.quality.reasons  # usable by the user's choice, reasons still said
