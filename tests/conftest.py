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
