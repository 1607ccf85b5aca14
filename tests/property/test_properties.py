"""Property tests (hypothesis, derandomized): random valid geometries and pose sets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from factors.solve.pipeline import CalibrationOptions, calibrate
from kinematics.forward import forward_kinematics
from kinematics.geometry import PRESETS, Geometry, Workspace
from kinematics.inverse import leg_lengths
from kinematics.metrics import pose_errors
from kinematics.simulate import noise_for_level, simulate_campaign

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def geometries(draw):
    """Valid platforms of the paper's topology: every joint moved in radius (+-20 %), angle (+-8 deg)
    and height (+-20 mm), the two rings scaled independently, the home height varied."""
    paper = PRESETS["paper"].geometry
    floats = st.floats(-1, 1, allow_nan=False)

    def ring(points, scale):
        out = []
        for x, y, _ in points:
            r = np.hypot(x, y) * scale * (1 + 0.2 * draw(floats))
            a = np.arctan2(y, x) + np.deg2rad(8) * draw(floats)
            out.append([r * np.cos(a), r * np.sin(a), 20 * draw(floats)])
        return np.array(out)

    base = ring(paper.base_joints, draw(st.floats(0.7, 1.4)))
    platform = ring(paper.platform_joints, draw(st.floats(0.7, 1.4)))
    home = paper.home_height * draw(st.floats(0.8, 1.3))
    return Geometry(platform, base, np.zeros(6), home)


@SETTINGS
@given(geometries(), st.integers(0, 2**31 - 1), st.floats(0.2, 1.5))
def test_ik_fk_round_trip(geometry, seed, scale):
    rng = np.random.default_rng(seed)
    half = np.r_[40.0, 40.0, 40.0, np.deg2rad([4.0, 4.0, 4.0])] * scale
    poses = geometry.home_pose + rng.uniform(-1, 1, (200, 6)) * half
    fk = forward_kinematics(geometry, leg_lengths(geometry, poses))
    assert fk.converged.all()
    pos, ang = pose_errors(fk.poses, poses)
    assert pos.max() < 1e-8 and ang.max() < 1e-10


@SETTINGS
@given(geometries(), st.integers(0, 2**31 - 1), st.sampled_from([1.0, 0.5]), st.integers(30, 80))
def test_noise_free_calibration_recovers_truth(geometry, seed, scale, n):
    workspace = Workspace((40.0, 40.0, 40.0), (4.0, 4.0, 4.0))
    c = simulate_campaign(geometry, workspace, noise_for_level("mid"), n_samples=n, scale=scale, seed=seed)
    exact = replace(c.session, poses=c.calibration_poses)
    r = calibrate(exact, CalibrationOptions(prior_sigma_mm=None))
    assert r.converged
    assert np.abs(r.theta - c.true_parameters).max() < 1e-5


@SETTINGS
@given(
    geometry=geometries(),
    gravity=st.lists(st.floats(-0.5, 0.5), min_size=12, max_size=12),
    alpha=st.floats(-3e-5, 3e-5),
    reference=st.tuples(st.floats(0, 90), st.floats(-20, 30)),
    condition=st.tuples(st.floats(-90, 180), st.floats(-100, 100)),
)
def test_commands_at_conditions_round_trip_through_forward_kinematics(geometry, gravity, alpha, reference, condition):
    """IK at conditions, then FK at the same conditions, gives the pose back on any valid geometry."""
    from kinematics.conditions import ConditionTerms
    from kinematics.inverse import leg_lengths_at

    terms = ConditionTerms(np.array(reference), np.array(gravity).reshape(6, 2), np.full(6, alpha))
    poses = geometry.home_pose + np.array([[0.0] * 6, [3.0, -2.0, 1.0, 0.01, -0.02, 0.03]])
    c = np.array(condition)
    commands = leg_lengths_at(geometry, poses, terms, c)
    static = terms.static_from_commands(geometry, commands, np.tile(c, (2, 1)))
    np.testing.assert_allclose(static, leg_lengths(geometry, poses), atol=1e-9)
    back = forward_kinematics(geometry, static, initial=poses)
    assert back.converged.all()
    position, angle = pose_errors(back.poses, poses)
    assert position.max() < 1e-6 and angle.max() < 1e-8
