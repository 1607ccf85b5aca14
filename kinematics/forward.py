"""Forward kinematics: commanded leg lengths -> pose, by damped Newton.

Solves ``leg_lengths(geometry, q) = l`` for q, vectorised over N leg sets, with a
Levenberg-Marquardt damping per pose (paper section 2.2 uses plain Gauss-Newton;
damping keeps far-from-home starts stable). Every pose carries a converged flag:
an unconverged pose is returned as NaN, never as if it were good.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.geometry import Geometry
from kinematics.inverse import leg_lengths
from kinematics.jacobians import dl_dq


@dataclass(frozen=True)
class ForwardResult:
    """Outcome of :func:`forward_kinematics`.

    Attributes:
        poses: (N, 6) poses (mm, rad); NaN rows where not converged.
        converged: (N,) bool.
        iterations: (N,) Newton iterations used.
        residual_mm: (N,) max |leg length error| at the returned pose, mm.
    """

    poses: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual_mm: np.ndarray


def _damped_step(geometry: Geometry, q: np.ndarray, f: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """(n, 6) Levenberg-Marquardt steps at poses q (n, 6) with leg errors f (n, 6) and dampings mu (n,)."""
    J = dl_dq(geometry, q)
    JtJ = np.einsum("nki,nkj->nij", J, J)
    g = np.einsum("nki,nk->ni", J, f)
    # Scale damping by the diagonal (Marquardt) so mm and rad columns balance.
    diag = np.einsum("nii->ni", JtJ)
    A = JtJ + (mu[:, None] * diag)[:, :, None] * np.eye(6)
    return -np.linalg.solve(A, g[..., None])[..., 0]


def forward_kinematics(
    geometry: Geometry,
    lengths: np.ndarray,
    initial: np.ndarray | None = None,
    tol_mm: float = 1e-10,
    max_iterations: int = 50,
) -> ForwardResult:
    """Poses at which the model's commanded leg lengths equal ``lengths``.

    Args:
        geometry: the model.
        lengths: (N, 6) or (6,) commanded leg lengths, mm.
        initial: (N, 6) or (6,) start poses (mm, rad); default the home pose.
        tol_mm: convergence when every leg matches to this, mm.
        max_iterations: Newton iterations per pose at most.

    Returns:
        A :class:`ForwardResult`; ``converged`` is False for leg sets with no
        pose (unreachable) or no convergence within ``max_iterations``.
    """
    target = np.atleast_2d(np.asarray(lengths, dtype=float))
    n = target.shape[0]
    q = np.empty((n, 6))
    q[:] = geometry.home_pose if initial is None else initial
    mu = np.full(n, 1e-6)
    f = leg_lengths(geometry, q) - target
    cost = np.einsum("ni,ni->n", f, f)
    iterations = np.zeros(n, dtype=int)
    active = np.max(np.abs(f), axis=1) > tol_mm
    active &= np.all(np.isfinite(f), axis=1)
    for _ in range(max_iterations):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        q_new = q[idx] + _damped_step(geometry, q[idx], f[idx], mu[idx])
        f_new = leg_lengths(geometry, q_new) - target[idx]
        cost_new = np.einsum("ni,ni->n", f_new, f_new)
        better = np.isfinite(cost_new) & (cost_new <= cost[idx])
        acc = idx[better]
        q[acc] = q_new[better]
        f[acc] = f_new[better]
        cost[acc] = cost_new[better]
        mu[acc] = np.maximum(mu[acc] * 0.1, 1e-12)
        rej = idx[~better]
        mu[rej] *= 10.0
        iterations[idx] += 1
        done = np.max(np.abs(f[idx]), axis=1) <= tol_mm
        stuck = mu[idx] > 1e8
        active[idx[done | stuck]] = False
    residual = np.max(np.abs(f), axis=1)
    converged = residual <= tol_mm  # also False for NaN residuals
    poses = q.copy()
    poses[~converged] = np.nan
    return ForwardResult(poses, converged, iterations, residual)
