"""The learned-noise stage: its hat matrix against a dense computation, and recovery of a known noise."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from factors.options import CalibrationOptions
from factors.problem.normal_equations import dense_jacobian
from factors.solve.noise import _hat_blocks, variance_components
from factors.solve.pipeline import build_problem, calibrate
from kinematics.session import Noise
from kinematics.simulate import simulate_campaign


def test_hat_blocks_match_the_dense_hat_matrix(paper, rng):
    c = simulate_campaign(paper.geometry, paper.workspace, Noise(0.02, 0.002, 0.01), n_samples=12, seed=4)
    problem = build_problem(c.session, CalibrationOptions())
    state = problem.initial_state()
    weights = (rng.uniform(size=(12, 6)) > 0.2).astype(float)
    H, _, ev = problem.information(state, weights)
    M = weights[:, :, None] * problem.W
    A = dense_jacobian(M, ev.G, ev.P).reshape(72, -1)
    hat = A @ np.linalg.inv(H) @ A.T
    blocks = _hat_blocks(ev, M, np.linalg.inv(H))
    for n in range(12):
        np.testing.assert_allclose(blocks[n], hat[6 * n : 6 * n + 6, 6 * n : 6 * n + 6], atol=1e-12)


def test_variance_components_recover_a_mis_declared_noise_per_group(paper):
    """Gaussian data, no impulses, 400 samples: one step from the truth's scale stays at it; from a wrong one it
    moves there; the redundancy is the kept count minus about the parameter count."""
    c = simulate_campaign(
        paper.geometry, paper.workspace, Noise(0.02, 0.002), n_samples=400, seed=6, impulse_probability=0.0
    )
    wrong = replace(c.session, noise=Noise(0.04, 0.001))
    r = calibrate(wrong)
    ratios = r.noise.ratios()
    assert abs(ratios["position"] - 0.5) < 0.03 and abs(ratios["orientation"] - 2.0) < 0.12, ratios
    problem = build_problem(replace(c.session, noise=r.noise.estimated), CalibrationOptions())
    factors, redundancy = variance_components(
        problem, problem.initial_state().retract(np.r_[r.theta, np.zeros(0)]), np.ones((400, 6))
    )
    assert all(abs(f - 1) < 0.01 for f in factors.values()), factors  # a fixed point
    assert abs(sum(redundancy.values()) - (2400 - 42)) < 5  # redundancy = observations - parameters (+ prior)
