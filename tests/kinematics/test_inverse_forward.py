import itertools

import numpy as np
import pytest

from kinematics.forward import forward_kinematics
from kinematics.inverse import leg_lengths, leg_vectors
from kinematics.metrics import pose_errors
from tests.conftest import workspace_poses

# Round trip tolerance: the solver stops at 1e-10 mm leg error; J_q^-1 amplifies
# it by < 10 here, so 1e-9 mm and 1e-9 deg is met with margin.
TOL_MM = 1e-9
TOL_DEG = 1e-9


def _corners(preset, scale):
    lower, upper = preset.workspace.bounds(preset.geometry.home_pose, scale)
    return np.array([np.where(bits, upper, lower) for bits in itertools.product([0, 1], repeat=6)])


def _assert_round_trip(geometry, poses):
    fk = forward_kinematics(geometry, leg_lengths(geometry, poses))
    assert fk.converged.all()
    pos, ang = pose_errors(fk.poses, poses)
    assert pos.max() < TOL_MM
    assert np.rad2deg(ang).max() < TOL_DEG
    return fk


def test_round_trip_over_workspace(paper, rng):
    _assert_round_trip(paper.geometry, workspace_poses(paper, 2000, rng))


@pytest.mark.parametrize("scale", [1.0, 1.2])
def test_round_trip_at_corners_and_beyond(paper, scale):
    _assert_round_trip(paper.geometry, _corners(paper, scale))


def test_round_trip_on_perturbed_geometry(paper, rng):
    geometry = paper.geometry.with_parameters(rng.uniform(-1, 1, 42))
    _assert_round_trip(geometry, workspace_poses(paper, 500, rng))


def test_single_pose_shapes(paper):
    q = paper.geometry.home_pose
    assert leg_lengths(paper.geometry, q).shape == (6,)
    assert leg_vectors(paper.geometry, q).shape == (6, 3)
    fk = forward_kinematics(paper.geometry, leg_lengths(paper.geometry, q))
    assert fk.poses.shape == (1, 6)


def test_unreachable_lengths_are_flagged_not_returned(paper):
    home = leg_lengths(paper.geometry, paper.geometry.home_pose)
    # legs 1 and 2 of 10 mm cannot span base joints 781 mm apart with platform
    # joints 120 mm apart: no pose exists
    split = np.r_[10.0, 10.0, home[2:]]
    bad = np.stack([home, split, np.full(6, 1.0), home])
    fk = forward_kinematics(paper.geometry, bad)
    assert fk.converged.tolist() == [True, False, False, True]
    assert np.isnan(fk.poses[1]).all() and np.isnan(fk.poses[2]).all()
    assert fk.residual_mm[1] > 1.0


def test_non_finite_lengths_are_not_converged(paper):
    home = leg_lengths(paper.geometry, paper.geometry.home_pose)
    bad = home.copy()
    bad[2] = np.nan
    fk = forward_kinematics(paper.geometry, np.stack([bad, home]))
    assert fk.converged.tolist() == [False, True]
