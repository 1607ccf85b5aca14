"""Pose sets for the pose-dependent condition terms: the information of a pose measured at every condition.

A campaign measures one pose list at each of C conditions (docs/conditions.md, "Designing"). For the
``gravity-statics`` term the poses must change the leg forces differently at each elevation, or the
statics' coefficients cannot be told from the per-leg offsets and curves; for ``thermal-plates`` the leg
directions must vary. A pose's information is then the stacked block of its C measurements, ``A_m``
(6C x n_params): rows ``W_m G_m(c)`` with ``G`` the leg-parameter Jacobian of the full layout at the pose
and condition c (:func:`kinematics.leg_residual.leg_residual_and_jacobian`, features at the pose) and
``W_m`` the whitening at the pose. The greedy and exchange of :mod:`kinematics.design` choose the poses
by ``log det`` of the information (D-optimal, invariant to the parameters' units).
"""

from __future__ import annotations

import numpy as np

from kinematics.conditions import condition_features
from kinematics.geometry import Geometry
from kinematics.leg_noise import whitening_matrices
from kinematics.leg_residual import SampleArrays, leg_residual_and_jacobian, stacked_jacobian
from kinematics.parameters import ParameterLayout
from kinematics.session import Noise

# candidates a condition design considers at most (the first of the Latin hypercube inside the limits): each
# carries 6C rows, so 2,000 would take ~15 s on two cores
CONDITION_DESIGN_CANDIDATES = 600
# prior 1-sigma of the expansion coefficients in a design (1/K): the calibration's default prior
DESIGN_EXPANSION_PRIOR_PER_K = 1e-5


def condition_blocks(
    geometry: Geometry, poses: np.ndarray, noise: Noise, layout: ParameterLayout, conditions: np.ndarray
) -> np.ndarray:
    """(M, 6C, n_params) whitened Jacobian blocks of M poses (mm, rad) each measured at the C conditions (C, 2).

    The terms vanish at the conditions' mean (the calibration's default reference).
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    m, C = q.shape[0], conditions.shape[0]
    arrays = SampleArrays.build(geometry, np.zeros((m, 6)), q)
    W = whitening_matrices(geometry, q, noise)  # (M, 6, 6)
    theta = np.zeros(layout.n_params)
    if layout.thermal:
        theta[layout.term_indices("thermal")] = 1.2e-5
    blocks = np.empty((m, C, 6, layout.n_params))
    reference = conditions.mean(axis=0)
    for k, condition in enumerate(conditions):
        c = np.tile(condition, (m, 1))
        features = condition_features(c, reference, geometry, q if layout.pose_dependent else None)
        _, G = leg_residual_and_jacobian(
            arrays.R,
            arrays.offset_vectors,
            arrays.length_offsets,
            arrays.measured_lengths,
            layout.blocks(theta),
            True,
            arrays.length_scales,
            layout,
            features,
        )
        blocks[:, k] = W @ stacked_jacobian(G)
    return blocks.reshape(m, 6 * C, layout.n_params)


def design_prior(layout: ParameterLayout, prior_sigma_mm: float) -> np.ndarray:
    """(n, n) diagonal prior information of a design: ``prior_sigma_mm`` on mm parameters, the expansion
    prior on 1/K ones, a tight tie on the shared columns (they are one unknown)."""
    units = np.array(layout.units)
    sigmas = np.where(units == "1/K", DESIGN_EXPANSION_PRIOR_PER_K, prior_sigma_mm)
    P = np.diag(1.0 / sigmas**2)
    ties = layout.shared_constraints()
    if ties is not None:
        P += ties.T @ ties / (1e-3 * DESIGN_EXPANSION_PRIOR_PER_K) ** 2
    return P


def term_sigmas(A: np.ndarray, P: np.ndarray, layout: ParameterLayout) -> dict[str, float]:
    """{term: RMS predicted 1-sigma of its coefficients} (unit per term) of blocks A (N, r, n) and prior P."""
    F = np.einsum("nki,nkj->ij", A, A) + P
    variances = np.diag(np.linalg.inv(F))
    return {term: float(np.sqrt(variances[layout.term_indices(term)].mean())) for term in layout.terms}
