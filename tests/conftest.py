"""Shared fixtures: the paper preset and seeded generators."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

from kinematics.geometry import PRESETS


@pytest.fixture
def paper():
    return PRESETS["paper"]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def workspace_poses(preset, n, rng, scale=1.0):
    """(n, 6) uniform poses (mm, rad) in the preset's workspace scaled by ``scale``."""
    lower, upper = preset.workspace.bounds(preset.geometry.home_pose, scale)
    return rng.uniform(lower, upper, (n, 6))


def central_difference(fn, x, eps):
    """Central-difference Jacobian of fn: (n,) -> (m,) at x, (m, n)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = eps
        cols.append((fn(x + dx) - fn(x - dx)) / (2 * eps))
    return np.stack(cols, axis=-1)


def corrupted_session(seed: int = 3, share: float = 0.4, n_samples: int = 40):
    """A paper-preset Session with ``share`` of its pose components spoiled by 1 mm / 0.1 deg impulses.

    The robust stage rejects them, and the quality gate then finds the calibration not usable (more than
    ``max_rejected_share`` of the components rejected): the tests' stand-in for a campaign gone wrong.
    """
    from dataclasses import replace

    from kinematics.session import Noise
    from kinematics.simulate import simulate_campaign

    preset = PRESETS["paper"]
    c = simulate_campaign(preset.geometry, preset.workspace, Noise(0.0167, 0.00167), n_samples=n_samples, seed=seed)
    r = np.random.default_rng(seed)
    poses = c.session.poses.copy()
    spoiled = r.random(poses.shape) < share
    poses += spoiled * r.choice([-1.0, 1.0], poses.shape) * np.r_[1.0, 1.0, 1.0, np.deg2rad([0.1, 0.1, 0.1])]
    return replace(c.session, poses=poses)
