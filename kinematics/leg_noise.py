"""Measurement noise propagated into leg space, and its whitening (pure numpy).

With measured pose ``q_m = q + delta``, ``delta ~ N(0, S_pose)`` and leg readings
with noise ``s_leg``, the leg residual ``r = l - l_model(q_m)`` has covariance
``C = J_q S_pose J_q^T + s_leg^2 I`` (full 6x6: the legs of one sample share the
pose error). We whiten with ``W = S_eff^{-1/2} J_q^{-1}`` where
``S_eff = S_pose + s_leg^2 J_q^{-1} J_q^{-T}`` (symmetric square root), which
satisfies ``W C W^T = I``. When ``s_leg = 0``, ``W r`` is exactly the measured
pose error divided by its sigmas, component by component: that is what lets the
robust stage down-weight a single corrupted pose component (the paper's
impulses) instead of the whole sample.

``J_q`` is evaluated at the nominal geometry and the measured pose; the
parameters move the legs by ~1 mm in ~600 mm, which changes ``W`` by ~0.2 %.
"""

from __future__ import annotations

import numpy as np

from kinematics.geometry import Geometry
from kinematics.jacobians import dl_dq
from kinematics.session import Noise


def invert_jacobians(J: np.ndarray, field: str = "samples") -> np.ndarray:
    """(N, 6, 6) inverses of per-sample leg Jacobians ``J``; a singular (or non-finite) one is an input error.

    Raises:
        InputError: naming ``field[k]``, the first sample whose legs do not determine its pose.
    """
    from kinematics.errors import InputError

    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(J), axis=(1, 2))
        cond = np.full(len(J), np.inf)
        cond[finite] = np.linalg.cond(J[finite])
    bad = ~(cond < 1e12)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{field}[{k}]",
            "at this pose the legs do not determine the platform (a singular leg Jacobian): the pose or the "
            "geometry is not physical (mm and deg expected)",
        )
    return np.linalg.inv(J)


def whitening_matrices(geometry: Geometry, poses: np.ndarray, noise: Noise) -> np.ndarray:
    """Per-sample whitening matrices of the leg residuals.

    Args:
        geometry: model at which ``J_q`` is evaluated (the nominal).
        poses: (N, 6) measured poses (mm, rad).
        noise: 1-sigma noise.

    Returns:
        (N, 6, 6) matrices ``W`` with ``W C W^T = I``.
    """
    return whitening_from_jacobians(dl_dq(geometry, poses), noise)


def whitening_from_jacobians(J: np.ndarray, noise: Noise, J_inv: np.ndarray | None = None) -> np.ndarray:
    """(N, 6, 6) whitening matrices for leg residuals with (N, 6, 6) Jacobians ``J`` w.r.t. the noisy pose.

    ``J`` is d(leg lengths)/d(measured pose parameters) (mm/mm, mm/rad), in
    whichever frame the pose was measured (the base frame, or the tracker's);
    ``J_inv`` its inverse when already known.
    """
    J_inv = invert_jacobians(J) if J_inv is None else J_inv
    sigma = noise.pose_sigmas
    if noise.leg_length_mm == 0.0:
        return J_inv / sigma[None, :, None]
    S_eff = np.einsum("i,ij->ij", sigma**2, np.eye(6))[None] + noise.leg_length_mm**2 * (
        J_inv @ np.swapaxes(J_inv, 1, 2)
    )
    evals, evecs = np.linalg.eigh(S_eff)
    inv_sqrt = np.einsum("nij,nj,nkj->nik", evecs, 1.0 / np.sqrt(evals), evecs)
    return inv_sqrt @ J_inv


def leg_covariances(geometry: Geometry, poses: np.ndarray, noise: Noise) -> np.ndarray:
    """(N, 6, 6) leg-space covariances ``J_q S_pose J_q^T + s_leg^2 I`` in mm^2."""
    J = dl_dq(geometry, poses)
    S = noise.pose_sigmas**2
    return np.einsum("nik,k,njk->nij", J, S, J) + noise.leg_length_mm**2 * np.eye(6)
