"""GTSAM's LM (factors.solve.lm) does every solve of the kept set in the batch calibration, and solves the same
problem as the numpy Gauss-Newton kernel (factors.solve.gauss_newton): in the default pipeline LM solves after the
robust stage's IRLS has decided the kept set (and between the learned noise's rounds), takes real iterations, and
lands where the kernel lands at the same weights; from a start 0.3 posterior sigma off it does the same. The
covariance from LM's final linearisation equals gtsam.Marginals' (the oracle) on both presets, base and tracker
frame."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from factors.options import CalibrationOptions
from factors.solve import pipeline
from factors.solve.gauss_newton import Loss, solve
from factors.solve.leg_factor import BatchEvaluator, build_graph
from factors.solve.lm import solve_lm
from factors.solve.robust import robust_weights
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

TIGHT = {"relative_error_tol": 1e-15, "absolute_error_tol": 1e-15}  # LM run to the numerical floor
CASES = [("paper", 1, True), ("large-stroke", 2, True), ("paper", 3, False), ("large-stroke", 4, False)]


def _session(preset: str, seed: int, n: int = 60):
    p = PRESETS[preset]
    return simulate_campaign(p.geometry, p.workspace, noise_for_level("mid", 3), n_samples=n, seed=seed).session


def _lm(problem, start, weights, options):
    evaluator = BatchEvaluator(problem, problem.preconditioner(start, weights), origin=start.theta)
    graph = build_graph(evaluator, pipeline._noise_model(options))
    return solve_lm(graph, evaluator, start, weights, options), graph, evaluator


def _assert_kernel_agrees(problem, lm, start, sigma):
    kernel = solve(problem, start, Loss("fixed", weights=lm.weights), tol=1e-11, max_linearizations=20)
    assert kernel.termination.converged
    relative = np.linalg.norm(lm.state.theta - kernel.state.theta) / np.linalg.norm(kernel.state.theta)
    # both stop at their numerical floors (the kernel's step 1e-11 mm, LM's relative error 1e-15)
    assert relative < 1e-9 and np.max(np.abs(lm.state.theta - kernel.state.theta) / sigma) < 1e-7, relative


@pytest.mark.parametrize(("preset", "seed", "estimate_noise"), CASES)
def test_lm_from_a_start_off_the_optimum_equals_the_numpy_kernel_at_the_same_weights(preset, seed, estimate_noise):
    options = CalibrationOptions(estimate_noise=estimate_noise, **TIGHT)
    problem = pipeline.build_problem(_session(preset, seed), options)
    robust = robust_weights(problem, problem.initial_state(), options)
    covariance = np.linalg.inv(problem.information(robust.state, robust.weights)[0])
    sigma = np.sqrt(np.diag(covariance))[: problem.n_params]
    offset = 0.3 * sigma * np.random.default_rng(seed).choice([-1.0, 1.0], sigma.size)
    start = replace(robust.state, theta=robust.state.theta + offset)
    lm, _, _ = _lm(problem, start, robust.weights, options)
    assert lm.converged and lm.iterations >= 2, lm.termination.message  # real iterations
    _assert_kernel_agrees(problem, lm, start, sigma)


@pytest.mark.parametrize(("preset", "seed", "estimate_noise"), CASES)
def test_lm_does_the_solves_of_the_default_pipeline(preset, seed, estimate_noise):
    from factors.solve.lm import LMPolish

    options = CalibrationOptions(estimate_noise=estimate_noise)
    session = _session(preset, seed)
    result = pipeline.calibrate(session, options)
    assert result.converged and result.stage_iterations["lm"] >= 2, result.terminations["lm"].message
    assert "gauss_newton" not in result.stage_iterations  # no kernel polish: every solve of the kept set is LM's
    # the pipeline's stages replayed: the final solve's start, and LM's solution from it
    problem = pipeline.build_problem(session, options)
    polish = LMPolish(problem, options)
    robust = robust_weights(problem, problem.initial_state(), options, polish)
    lm = polish.solve(robust.state, robust.weights)
    np.testing.assert_array_equal(lm.state.theta, result.theta)
    # the kernel from the same start at the same weights lands on the same solution
    _assert_kernel_agrees(problem, lm, robust.state, np.sqrt(np.diag(result.covariance)))


def _tracker_session():
    from tests.factors.result.test_registration import _tracker_campaign

    return _tracker_campaign(8)[0]


@pytest.mark.parametrize("case", ["paper", "large-stroke", "tracker"])
def test_covariance_from_the_final_linearisation_equals_gtsam_marginals(case):
    from factors.solve.covariance import joint_covariance

    options = CalibrationOptions()
    session = _tracker_session() if case == "tracker" else _session(case, 7, n=80)
    problem = pipeline.build_problem(session, options)
    robust = robust_weights(problem, problem.initial_state(), options)
    lm, graph, evaluator = _lm(problem, robust.state, robust.weights, options)
    covariance, method = joint_covariance(lm.linear, evaluator)
    marginals = gtsam.Marginals(graph, lm.values).jointMarginalCovariance(gtsam.KeyVector(evaluator.keys)).fullMatrix()
    oracle = evaluator.covariance_of_state(marginals)
    scale = np.sqrt(np.outer(np.diag(oracle), np.diag(oracle)))
    assert method.startswith("inverse of the information")
    assert ("joint with base_T_tracker, platform_T_target" in method) == (case == "tracker")
    # Marginals linearises at LM's solution after its last Gauss-Newton step (~1e-6 sigma away): same figures
    np.testing.assert_allclose(covariance / scale, oracle / scale, rtol=0, atol=1e-8)
