"""Statistical accuracy checks on the accuracy protocol of docs/formats.md (seeded, slow).

Tolerances: the estimator must be within 1.2x of the Cramer-Rao bound and below
half of the paper's robust-LM figures; covariance honesty by NEES (mean 42,
standard error sqrt(2*42/trials)) and by predicted-vs-measured validation error.
"""

import numpy as np
import pytest

from factors.solve.pipeline import calibrate
from kinematics.bound import expected_validation_errors, fisher_information
from kinematics.metrics import commanded_pose_errors
from kinematics.simulate import noise_for_level, simulate_campaign

pytestmark = pytest.mark.slow

# Table 3 of the paper, robust LM, mean errors (mm, deg)
PAPER_ROBUST = {1.0: (0.0329, 0.0034), 0.1: (0.1905, 0.0194)}


def _trials(paper, scale, n_trials, impulse_probability=0.05, seed0=1000):
    for seed in range(seed0, seed0 + n_trials):
        yield simulate_campaign(
            paper.geometry,
            paper.workspace,
            noise_for_level("mid", 3),
            scale=scale,
            seed=seed,
            impulse_probability=impulse_probability,
        )


@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_robust_reaches_the_bound_and_halves_the_paper(paper, scale):
    errors, bound = [], []
    for c in _trials(paper, scale, 20):
        r = calibrate(c.session)
        pos, ang = commanded_pose_errors(r.model, c.truth, c.validation_poses)
        errors.append((pos.mean(), np.rad2deg(ang).mean()))
        F = fisher_information(c.truth, c.calibration_poses, c.session.noise)
        bp, ba = expected_validation_errors(c.truth, c.validation_poses, np.linalg.inv(F))
        bound.append((bp.mean(), np.rad2deg(ba).mean()))
    mean_pos, mean_ang = np.mean(errors, axis=0)
    bound_pos, bound_ang = np.mean(bound, axis=0)
    assert mean_pos <= 1.2 * bound_pos
    assert mean_ang <= 1.2 * bound_ang
    paper_pos, paper_ang = PAPER_ROBUST[scale]
    assert mean_pos < 0.5 * paper_pos
    assert mean_ang < 0.5 * paper_ang


def test_nees_of_the_42_parameters_is_honest(paper):
    n = 60
    nees = []
    for c in _trials(paper, 1.0, n, impulse_probability=0.0, seed0=2000):
        r = calibrate(c.session)
        d = r.theta - c.true_parameters
        nees.append(d @ np.linalg.solve(r.covariance, d))
    # NEES ~ chi2(42): mean 42, standard error sqrt(84 / n); allow 3 of them
    assert abs(np.mean(nees) - 42) < 3 * np.sqrt(84 / n)


def test_predicted_validation_error_matches_measured(paper):
    measured, predicted = [], []
    for c in _trials(paper, 1.0, 40, seed0=3000):
        r = calibrate(c.session)
        pos, ang = commanded_pose_errors(r.model, c.truth, c.validation_poses)
        measured.append((pos.mean(), ang.mean()))
        pp, pa = expected_validation_errors(r.model, c.validation_poses, r.covariance, n_draws=2000)
        predicted.append((pp.mean(), pa.mean()))
    ratio = np.mean(measured, axis=0) / np.mean(predicted, axis=0)
    assert np.all(np.abs(ratio - 1.0) < 0.2), ratio


def test_learned_noise_makes_a_wrong_declaration_harmless(paper):
    """Paper protocol, scale 1, mid noise, 8 seeded trials: noise declared x0.5 and x2, together and per group."""
    from dataclasses import replace

    from kinematics.bound import pose_sensitivity

    cases = {"right": (1, 1), "half": (0.5, 0.5), "double": (2, 2), "pos half, ori double": (0.5, 2)}
    cases["pos double, ori half"] = (2, 0.5)
    stats = {k: {"rms": [], "predicted": [], "false": [], "recall": []} for k in cases}
    for c in _trials(paper, 1.0, 8, seed0=500):
        S = pose_sensitivity(c.truth, c.validation_poses)[:, :3]
        for name, (fp, fo) in cases.items():
            n = c.session.noise
            declared = replace(n, position_mm=n.position_mm * fp, orientation_deg=n.orientation_deg * fo)
            r = calibrate(replace(c.session, noise=declared))
            pos, _ = commanded_pose_errors(r.model, c.truth, c.validation_poses)
            stats[name]["rms"].append(np.sqrt(np.mean(pos**2)))
            stats[name]["predicted"].append(np.sqrt(np.mean(np.einsum("nij,jk,nik->n", S, r.covariance, S))))
            rejected = r.weights == 0
            stats[name]["false"].append(rejected[~c.calibration_impulses].mean())
            stats[name]["recall"].append(rejected[c.calibration_impulses].mean())
    right = np.mean(stats["right"]["rms"])
    for name, s in stats.items():
        rms = np.mean(s["rms"])
        assert rms <= 1.1 * right, (name, rms, right)
        assert 0.8 <= np.mean(s["predicted"]) / rms <= 1.25, name
        assert np.mean(s["false"]) <= 0.01, name
        assert np.mean(s["recall"]) >= np.mean(stats["right"]["recall"]) - 1e-9, name


def test_tolerance_prior_extrapolates_within_the_bayesian_bound(paper):
    """Calibrate at 1/10 of the workspace, validate over all of it, prior matched to the U(-1, 1) mm tolerance."""
    from factors.options import CalibrationOptions, PriorSigmas
    from kinematics.bound import bayesian_covariance
    from kinematics.simulate import latin_hypercube_poses

    sigma = 2 / np.sqrt(12)
    options = CalibrationOptions(
        priors=PriorSigmas(platform_joints_mm=sigma, base_joints_mm=sigma, length_offsets_mm=sigma)
    )
    errors, bound = [], []
    for k, c in enumerate(_trials(paper, 0.1, 20, seed0=1)):
        full = latin_hypercube_poses(paper.workspace, paper.geometry.home_pose, 30, 1.0, np.random.default_rng(k))
        r = calibrate(c.session, options)
        errors.append(commanded_pose_errors(r.model, c.truth, full)[0].mean())
        cov = bayesian_covariance(c.truth, c.calibration_poses, c.session.noise, sigma)
        bound.append(expected_validation_errors(c.truth, full, cov, n_draws=2000, seed=k)[0].mean())
    assert np.mean(errors) <= 1.1 * np.mean(bound), (np.mean(errors), np.mean(bound))
