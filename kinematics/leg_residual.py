"""Leg-length residuals of measured samples as a function of the 42 parameters.

For a sample (commanded lengths ``l``, measured pose ``q``) and per-leg
parameters ``theta_i = [dp_i, dl_i, db_i]`` (mm), the residual is
``r_i = l_i - (|t + R (p_i + dp_i) - (b_i + db_i)| - offset_i - dl_i)``.
This one function serves the GTSAM factor (one sample) and the vectorised
linearisation (N samples): every array may carry leading sample axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.geometry import N_LEGS, PARAMS_PER_LEG, Geometry
from kinematics.rotations import rpy_to_matrix


@dataclass(frozen=True)
class SampleArrays:
    """Constants of N samples, precomputed once.

    Attributes:
        R: (N, 3, 3) rotations of the measured poses.
        offset_vectors: (N, 6, 3) ``t + R p_i - b_i`` at the nominal joints, mm.
        length_offsets: (6,) nominal length offsets, mm.
        measured_lengths: (N, 6) commanded leg lengths, mm.
    """

    R: np.ndarray
    offset_vectors: np.ndarray
    length_offsets: np.ndarray
    measured_lengths: np.ndarray

    @classmethod
    def build(cls, nominal: Geometry, leg_lengths: np.ndarray, poses: np.ndarray) -> SampleArrays:
        """From (N, 6) leg lengths (mm) and (N, 6) measured poses (mm, rad)."""
        R = rpy_to_matrix(poses[:, 3:])
        offsets = poses[:, None, :3] + np.einsum("njk,ik->nij", R, nominal.platform_joints) - nominal.base_joints
        return cls(R, offsets, nominal.length_offsets, np.asarray(leg_lengths, dtype=float))


def leg_residual_and_jacobian(
    R: np.ndarray,
    offset_vectors: np.ndarray,
    length_offsets: np.ndarray,
    measured_lengths: np.ndarray,
    theta: np.ndarray,
    want_jacobian: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Residuals ``l - l_model`` and their per-leg Jacobians.

    Args:
        R: (..., 3, 3) measured rotations.
        offset_vectors: (..., 6, 3) mm.
        length_offsets: (6,) mm.
        measured_lengths: (..., 6) mm.
        theta: (6, 7) per-leg parameters, mm.
        want_jacobian: also return the Jacobian.

    Returns:
        ((..., 6) residuals mm, (..., 6, 7) ``d r_i / d theta_i`` (mm/mm) or None).
    """
    L = offset_vectors + theta[:, 0:3] @ np.swapaxes(R, -1, -2) - theta[:, 4:7]
    norm = np.sqrt(np.sum(L * L, axis=-1))
    residual = measured_lengths - (norm - length_offsets - theta[:, 3])
    if not want_jacobian:
        return residual, None
    u = L / norm[..., None]
    G = np.empty((*L.shape[:-1], PARAMS_PER_LEG))
    G[..., 0:3] = -(u @ R)
    G[..., 3] = 1.0
    G[..., 4:7] = u
    return residual, G


def stacked_jacobian(G: np.ndarray) -> np.ndarray:
    """Expand (N, 6, 7) per-leg Jacobians into the (N, 6, 42) block-diagonal form."""
    n = G.shape[0]
    J = np.zeros((n, N_LEGS, N_LEGS, PARAMS_PER_LEG))
    idx = np.arange(N_LEGS)
    J[:, idx, idx, :] = G
    return J.reshape(n, N_LEGS, N_LEGS * PARAMS_PER_LEG)
