import numpy as np
import pytest

from kinematics.inverse import leg_lengths
from kinematics.simulate import IMPULSE_DEG, IMPULSE_MM, noise_for_level, simulate_campaign


def _campaign(paper, **kw):
    kw.setdefault("noise", noise_for_level("mid", 3))
    return simulate_campaign(paper.geometry, paper.workspace, **kw)


def test_same_seed_same_data(paper):
    a, b = _campaign(paper, seed=7), _campaign(paper, seed=7)
    np.testing.assert_array_equal(a.session.poses, b.session.poses)
    np.testing.assert_array_equal(a.true_parameters, b.true_parameters)
    c = _campaign(paper, seed=8)
    assert not np.array_equal(a.session.poses, c.session.poses)


def test_protocol_shapes_and_exact_legs(paper):
    c = _campaign(paper, n_samples=50, n_validation=30, seed=1)
    assert c.session.leg_lengths.shape == (50, 6) and c.validation.poses.shape == (30, 6)
    assert np.all(np.abs(c.true_parameters) <= 1.0)
    # the legs are the exact commands of the true machine at the true pose
    np.testing.assert_allclose(c.session.leg_lengths, leg_lengths(c.truth, c.calibration_poses), atol=1e-12)


@pytest.mark.parametrize("scale", [1.0, 0.5, 0.2, 0.1])
def test_poses_fill_the_scaled_box(paper, scale):
    c = _campaign(paper, n_samples=200, scale=scale, seed=2)
    lower, upper = paper.workspace.bounds(paper.geometry.home_pose, scale)
    q = c.calibration_poses
    assert np.all(q >= lower) and np.all(q <= upper)
    # Latin hypercube: every one of 200 strata per axis holds exactly one pose
    strata = np.floor((q - lower) / (upper - lower) * 200).astype(int)
    for axis in range(6):
        assert sorted(strata[:, axis]) == list(range(200))


def test_sigma_readings():
    assert noise_for_level("mid", 3).position_mm == pytest.approx(0.05 / 3)
    assert noise_for_level("mid", 1).orientation_deg == pytest.approx(0.005)
    assert noise_for_level("high", 3).position_mm == pytest.approx(0.1 / 3)
    with pytest.raises(ValueError, match="noise level"):
        noise_for_level("extreme")
    with pytest.raises(ValueError, match="sigma_reading"):
        noise_for_level("mid", 2)


def test_gaussian_noise_sigma_within_sampling_error(paper):
    n = 4000
    noise = noise_for_level("high", 1)
    c = _campaign(paper, noise=noise, n_samples=n, seed=3, impulse_probability=0.0)
    err = c.session.poses - c.calibration_poses
    sample_sigma = err.std(axis=0, ddof=1)
    # relative standard error of a sample sigma is 1/sqrt(2(n-1)); allow 4 of them
    tol = 4 / np.sqrt(2 * (n - 1))
    np.testing.assert_allclose(sample_sigma / noise.pose_sigmas, 1.0, atol=tol)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * noise.pose_sigmas / np.sqrt(n))


def test_impulse_rate_and_size_within_sampling_error(paper):
    n = 4000
    noise = noise_for_level("low", 3)
    c = _campaign(paper, noise=noise, n_samples=n, seed=4)
    rate = c.calibration_impulses.mean()
    m = c.calibration_impulses.size
    assert abs(rate - 0.05) < 4 * np.sqrt(0.05 * 0.95 / m)
    err = c.session.poses - c.calibration_poses
    magnitude = np.array([IMPULSE_MM] * 3 + [np.deg2rad(IMPULSE_DEG)] * 3)
    hit = np.abs(err[c.calibration_impulses]) / np.broadcast_to(magnitude, err.shape)[c.calibration_impulses]
    # impulse components: |error| = impulse +- a few sigma of Gaussian noise
    assert np.all(np.abs(hit - 1.0) < 0.1)
    signs = np.sign(err[c.calibration_impulses])
    assert abs(signs.mean()) < 4 / np.sqrt(signs.size)


def test_validation_scale_extrapolation(paper):
    c = _campaign(paper, scale=0.1, validation_scale=1.0, seed=5)
    assert np.abs(c.calibration_poses[:, 0]).max() <= 5.0
    assert np.abs(c.validation_poses[:, 0]).max() > 5.0


def test_the_latin_hypercube_is_scipys_to_the_bit_and_leaves_the_parent_stream_alone():
    from scipy.stats import qmc

    from kinematics.simulate import latin_hypercube_unit

    for seed in range(4):
        for n in (1, 9, 50, 300):
            ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
            assert np.array_equal(latin_hypercube_unit(n, 6, ours), qmc.LatinHypercube(d=6, rng=theirs).random(n))
            assert np.array_equal(ours.random(4), theirs.random(4))  # the same stream afterwards
    unit = latin_hypercube_unit(40, 3, np.random.default_rng(1))
    strata = np.sort(np.floor(unit * 40), axis=0)
    assert np.array_equal(strata, np.tile(np.arange(40.0)[:, None], (1, 3)))  # each stratum once per dimension
