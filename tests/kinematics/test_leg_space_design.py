"""Designs that see the actuators' own errors (kinematics/leg_space_design.py): the both-sides sequence, and
each leg-space term's predicted sigma checked by Monte Carlo on an independently built linear model (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics.design import candidate_poses, design_poses
from kinematics.geometry import PRESETS, Workspace
from kinematics.inverse import leg_lengths
from kinematics.jacobians import dl_dtheta
from kinematics.leg_noise import whitening_matrices
from kinematics.leg_space_design import both_sides, leg_term_sigmas, with_room
from kinematics.simulate import noise_for_level

PAPER = PRESETS["paper"]


def test_both_sides_reaches_each_pose_from_below_then_from_above():
    poses = candidate_poses(PAPER.geometry, PAPER.workspace, 10, 0.8, None, 2)
    sequence = both_sides(PAPER.geometry, poses)
    legs = leg_lengths(PAPER.geometry, sequence).reshape(10, 4, 6)
    assert np.array_equal(sequence.reshape(10, 4, 6)[:, 1], poses) and np.array_equal(sequence[3::4], poses)
    assert np.all(legs[:, 1] > legs[:, 0]) and np.all(legs[:, 3] < legs[:, 2])  # every leg: up to it, down to it


def test_with_room_needs_a_z_range_larger_than_the_move():
    assert with_room(PAPER.workspace).half_range_mm[2] == PAPER.workspace.half_range_mm[2] - 1.0
    with pytest.raises(ValueError, match="approach: the workspace's z half range"):
        with_room(Workspace((10.0, 10.0, 0.5), (1.0, 1.0, 1.0)))


@pytest.mark.parametrize("term", ["backlash", "pitch", "stroke"])
def test_the_predicted_sigma_is_the_spread_of_least_squares_estimates(term):
    """400 noisy data sets of the linearised model with the term, built sample by sample and leg by leg, fitted by
    least squares with the same priors: the spread of the term's estimates is the predicted sigma (to 10 %: the
    standard error of a standard deviation from 400 draws is 3.5 %)."""
    g, noise = PAPER.geometry, noise_for_level("mid")
    poses = candidate_poses(g, PAPER.workspace, 30, 1.0, None, 3)
    W, J, legs = whitening_matrices(g, poses, noise), dl_dtheta(g, poses), leg_lengths(g, poses)
    low, high = legs.min(axis=0), legs.max(axis=0)  # the paper declares no stroke: the commanded range
    rows = []
    for n in range(len(poses)):
        columns = []
        for i in range(6):
            if term == "backlash":
                x = [0.0 if n == 0 else float(np.sign(legs[n, i] - legs[n - 1, i]))]
            elif term == "pitch":
                x = [np.sin(2 * np.pi * legs[n, i] / 5.0), np.cos(2 * np.pi * legs[n, i] / 5.0)]
            else:  # the model's stroke term: linear and quadratic over the leg's range
                u = (2 * legs[n, i] - low[i] - high[i]) / (high[i] - low[i])
                x = [u, u**2]
            columns += [W[n][:, i] * v for v in x]
        rows.append(np.hstack([W[n] @ J[n], np.array(columns).T]))
    X = np.vstack(rows)
    k = X.shape[1] - 42
    prior = np.r_[np.full(42, 1 / 10.0), np.full(k, 1 / 10.0)]
    rng = np.random.default_rng(5)
    truth = rng.normal(size=X.shape[1]) * 0.01
    Xp = np.vstack([X, np.diag(prior)])
    estimates = []
    for _ in range(400):
        y = np.r_[X @ truth + rng.normal(size=X.shape[0]), prior * truth + rng.normal(size=X.shape[1])]
        estimates.append(np.linalg.lstsq(Xp, y, rcond=None)[0][42:])
    spread = float(np.sqrt(np.mean(np.var(np.array(estimates), axis=0))))
    assert leg_term_sigmas(g, poses, noise)[term] == pytest.approx(spread, rel=0.10)


def test_designing_for_the_stroke_term_spreads_the_legs_and_determines_it_better():
    """kinematics/design.py with leg_terms: on the large-stroke preset (declared stroke) the stroke term's sigma
    falls below the parameters-only design's (measured 0.70x) at about the same parameter accuracy."""
    p, noise = PRESETS["large-stroke"], noise_for_level("mid")
    plain = design_poses(p.geometry, p.workspace, noise, 30)
    spread = design_poses(p.geometry, p.workspace, noise, 30, leg_terms=("stroke",))
    sigma = {
        name: leg_term_sigmas(p.geometry, d.poses, noise)["stroke"]
        for name, d in (("plain", plain), ("spread", spread))
    }
    ratio = sigma["spread"] / sigma["plain"]
    assert ratio < 0.9 and spread.predicted_rms_mm < 1.05 * plain.predicted_rms_mm
    with pytest.raises(ValueError, match="leg_terms: 'backlash' is not one of pitch, stroke, scale"):
        design_poses(p.geometry, p.workspace, noise, 30, leg_terms=("backlash",))
