"""Leg-length residuals of measured samples as a function of the 42 parameters.

For a sample (commanded lengths ``l``, measured pose ``q``) and per-leg
parameters ``theta_i = [dp_i, dl_i, db_i]`` (mm), the residual is
``r_i = l_i - (|t + R (p_i + dp_i) - (b_i + db_i)| - offset_i - dl_i) / s_i``,
with ``s_i`` the nominal length scale, times ``(1 + ds_i)`` when ``theta_i``
carries the 48-parameter model's eighth entry ``ds_i``.
This one function serves the GTSAM factor (one sample) and the vectorised
linearisation (N samples): every array may carry leading sample axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.conditions import N_PLATES, leg_features
from kinematics.geometry import N_LEGS, PARAMS_PER_LEG, Geometry
from kinematics.parameters import ParameterLayout
from kinematics.rotations import rpy_to_matrix
from kinematics.statics import N_STATICS


@dataclass(frozen=True)
class SampleArrays:
    """Constants of N samples, precomputed once.

    Attributes:
        R: (N, 3, 3) rotations of the measured poses.
        offset_vectors: (N, 6, 3) ``t + R p_i - b_i`` at the nominal joints, mm.
        length_offsets: (6,) nominal length offsets, mm.
        measured_lengths: (N, 6) commanded leg lengths, mm.
        length_scales: (6,) nominal length scales.
    """

    R: np.ndarray
    offset_vectors: np.ndarray
    length_offsets: np.ndarray
    measured_lengths: np.ndarray
    length_scales: np.ndarray

    @classmethod
    def build(cls, nominal: Geometry, leg_lengths: np.ndarray, poses: np.ndarray) -> SampleArrays:
        """From (N, 6) leg lengths (mm) and (N, 6) measured poses (mm, rad)."""
        R = rpy_to_matrix(poses[:, 3:])
        offsets = poses[:, None, :3] + np.einsum("njk,ik->nij", R, nominal.platform_joints) - nominal.base_joints
        return cls(R, offsets, nominal.length_offsets, np.asarray(leg_lengths, dtype=float), nominal.length_scales)


def leg_residual_and_jacobian(
    R: np.ndarray,
    offset_vectors: np.ndarray,
    length_offsets: np.ndarray,
    measured_lengths: np.ndarray,
    theta: np.ndarray,
    want_jacobian: bool = True,
    length_scales: np.ndarray | None = None,
    layout: ParameterLayout | None = None,
    features: np.ndarray | None = None,
    leg_basis: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Residuals ``l - l_model`` and their per-leg Jacobians.

    With condition terms (:mod:`kinematics.conditions`) the model's command is
    ``(|L| (1 - alpha dT) - offset - dl - a dcos - b dsin - f . s_stat) / s``; the leg terms
    (:mod:`kinematics.leg_terms`: backlash, pitch, stroke) subtract ``B . c`` from the numerator.

    Args:
        R: (..., 3, 3) measured rotations.
        offset_vectors: (..., 6, 3) mm.
        length_offsets: (6,) mm.
        measured_lengths: (..., 6) mm.
        theta: (6, k) per-leg parameters in ``layout``'s column order (default: 7, or 8 with ``ds_i``).
        want_jacobian: also return the Jacobian.
        length_scales: (6,) nominal length scales (default ones).
        layout: the parameter layout (default: inferred from k, without condition terms).
        features: (..., 3) ``[cos el - cos el_ref, sin el - sin el_ref, T - T_ref]`` per sample
            (:func:`kinematics.conditions.condition_features`), (..., 3 + 24) with the ``gravity-statics``
            features; required with condition terms.
        leg_basis: (..., 6, q) the leg terms' columns of each sample's commands
            (:func:`kinematics.leg_terms.leg_basis`); required with leg terms.

    Returns:
        ((..., 6) residuals mm, (..., 6, k) ``d r_i / d theta_i`` (per unit of each column) or None).
    """
    layout = layout or ParameterLayout(scale_factors=theta.shape[1] == PARAMS_PER_LEG + 1)
    if layout.terms and features is None:
        raise ValueError("features: condition terms need the per-sample condition features")
    if layout.leg_terms and leg_basis is None:
        raise ValueError("leg_basis: the leg terms need each sample's columns (kinematics.leg_terms.leg_basis)")
    L = offset_vectors + theta[:, 0:3] @ np.swapaxes(R, -1, -2) - theta[:, 4:7]
    norm = np.sqrt(np.sum(L * L, axis=-1))
    scale = np.ones(N_LEGS) if length_scales is None else length_scales
    if layout.scale_factors:
        scale = scale * (1.0 + theta[:, layout.column("ds")])
    shrink, gravity = _condition_parts(layout, theta, features)
    if layout.leg_terms:  # like a length offset that follows each leg's command (and its approach)
        gravity = gravity + np.einsum("...ij,ij->...i", leg_basis, theta[:, layout.leg_term_columns()])
    extension = norm * shrink - length_offsets - theta[:, 3] - gravity
    residual = measured_lengths - extension / scale
    if not want_jacobian:
        return residual, None
    G = _jacobian(L / norm[..., None], R, norm, shrink, scale, extension, layout, theta, features, leg_basis)
    return residual, G


def _jacobian(u, R, norm, shrink, scale, extension, layout: ParameterLayout, theta, features, basis) -> np.ndarray:
    """(..., 6, k) ``d r_i / d theta_i`` (see :func:`leg_residual_and_jacobian`); u (..., 6, 3) the legs' directions."""
    G = np.empty((*u.shape[:-1], theta.shape[1]))
    G[..., 0:3] = -(u @ R)
    G[..., 3] = 1.0
    G[..., 4:7] = u
    if layout.thermal:
        G[..., 0:3] *= shrink[..., None]
        G[..., 4:7] *= shrink[..., None]
        G[..., layout.column("ta")] = features[..., 2:3] * norm
    if layout.gravity:
        G[..., layout.column("ga")] = features[..., 0:1]
        G[..., layout.column("gb")] = features[..., 1:2]
    if layout.statics:
        first = layout.column("sw")
        G[..., first : first + N_STATICS] = leg_features(features)[..., :N_STATICS]
    if layout.plates:  # the rings' expansion lengthens the leg the pose needs: the command grows
        first = layout.column("tb")
        G[..., first : first + N_PLATES] = leg_features(features)[..., N_STATICS:]
    if layout.leg_terms:
        G[..., layout.leg_term_columns()] = basis
    G /= scale[:, None]
    if layout.scale_factors:  # not per unit of command: d r / d ds = extension / (s (1 + ds))
        G[..., layout.column("ds")] = extension / (scale * (1.0 + theta[:, layout.column("ds")]))
    return G


def _condition_parts(layout: ParameterLayout, theta: np.ndarray, features: np.ndarray | None):
    """(thermal factor ``1 - alpha dT``, length offset ``a dcos + b dsin (+ f_stat . s_stat + f_plates . beta)``
    mm), each (..., 6) or a scalar."""
    shrink, gravity = 1.0, 0.0
    if layout.gravity:
        a, b = theta[:, layout.column("ga")], theta[:, layout.column("gb")]
        gravity = features[..., 0:1] * a + features[..., 1:2] * b
    if layout.statics:
        first = layout.column("sw")
        f = leg_features(features)[..., :N_STATICS]
        gravity = gravity + np.einsum("...ij,ij->...i", f, theta[:, first : first + N_STATICS])
    if layout.plates:  # plate_features are minus the geometric change: it enters like a length offset
        first = layout.column("tb")
        f = leg_features(features)[..., N_STATICS:]
        gravity = gravity + np.einsum("...ij,ij->...i", f, theta[:, first : first + N_PLATES])
    if layout.thermal:
        shrink = 1.0 - features[..., 2:3] * theta[:, layout.column("ta")]
    return shrink, gravity


def stacked_jacobian(G: np.ndarray) -> np.ndarray:
    """Expand (N, 6, k) per-leg Jacobians into the (N, 6, 6k) block-diagonal form (k = 7 or 8)."""
    n, _, k = G.shape
    J = np.zeros((n, N_LEGS, N_LEGS, k))
    idx = np.arange(N_LEGS)
    J[:, idx, idx, :] = G
    return J.reshape(n, N_LEGS, N_LEGS * k)
