"""The leg-length factor: one GTSAM custom factor per measured sample.

A sample is six commanded leg lengths ``l`` (mm) and a measured pose ``q``
(mm, rad) in the base frame. The factor connects only the six per-leg
parameter variables ``theta_i = [dp_i (3), dl_i, db_i (3)]`` (mm; an eighth
entry, the scale error ``ds_i``, in the 48-parameter model). There are no pose
variables, so the graph keeps 6 variables whatever the sample count: GTSAM's
Python custom factors copy the Values on every call.

The GTSAM variables are the per-leg parameters in preconditioned coordinates,
``theta_i = T_i phi_i`` (``T_i`` 7x7 or 8x8, see :mod:`factors.graph`): the data
nearly confound ``dl_i`` with ``db_iz`` and ``dp_iz`` (all joints at z = 0), so
the raw information matrix reaches condition numbers of 1e8 and more, where
GTSAM's Cholesky reports an indeterminate system. In ``phi`` it is ~20.

Error (6,): ``e = M r`` with ``r = l - l_model(q; theta)`` from
:func:`kinematics.leg_residual.leg_residual_and_jacobian` and ``M`` a 6x6
matrix per sample, ``diag(sqrt(w)) W``: ``W`` whitens leg residuals into the
measured-pose error over its sigmas (:mod:`kinematics.leg_noise`) and ``w`` are
per-component robust weights (ones for plain least squares). ``M`` is a view
into an array the solver updates in place when it reweights.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from kinematics.geometry import N_LEGS
from kinematics.leg_residual import leg_residual_and_jacobian

LEG_KEYS: tuple[int, ...] = tuple(gtsam.symbol("l", i) for i in range(N_LEGS))


def _error(
    T: np.ndarray,
    R: np.ndarray,
    offsets: np.ndarray,
    length_offsets: np.ndarray,
    measured: np.ndarray,
    M: np.ndarray,
    length_scales: np.ndarray,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list | None,
) -> np.ndarray:
    phi = np.array([values.atVector(k) for k in LEG_KEYS])
    theta = np.einsum("ijk,ik->ij", T, phi)
    residual, G = leg_residual_and_jacobian(R, offsets, length_offsets, measured, theta, H is not None, length_scales)
    if H is not None:
        # Leg i's residual depends only on theta_i: column i of M times row i of G T_i.
        GT = np.einsum("ij,ijk->ik", G, T)
        blocks = M[:, :, None] * GT[None, :, :]  # (6 residuals, 6 legs, 7)
        for i in range(N_LEGS):
            H[i] = blocks[:, i, :]
    return M @ residual


def leg_length_factor(
    T: np.ndarray,
    R: np.ndarray,
    offsets: np.ndarray,
    length_offsets: np.ndarray,
    measured: np.ndarray,
    M: np.ndarray,
    noise_model: gtsam.noiseModel.Base,
    length_scales: np.ndarray | None = None,
) -> gtsam.CustomFactor:
    """A 6-D custom factor on the six leg variables for one sample.

    Args:
        T: (6, 7, 7) preconditioners, ``theta_i = T_i phi_i``.
        R: (3, 3) measured rotation.
        offsets: (6, 3) ``t + R p_i - b_i`` at the nominal joints, mm.
        length_offsets: (6,) nominal length offsets, mm.
        measured: (6,) commanded leg lengths, mm.
        M: (6, 6) residual matrix, read at every call (a view the solver may update).
        noise_model: 6-D model applied to ``M r`` (Unit, or Robust(Huber, Unit)).
        length_scales: (6,) nominal length scales (default ones).
    """
    scales = np.ones(N_LEGS) if length_scales is None else np.asarray(length_scales, dtype=float)
    return gtsam.CustomFactor(
        noise_model, list(LEG_KEYS), partial(_error, T, R, offsets, length_offsets, measured, M, scales)
    )
