"""Identifiability of the 42 (or 48) parameters from a pose set.

SVD of the whitened, weighted measurement Jacobian (priors excluded) with each
column scaled to unit norm, so that the figures do not depend on units. A
singular value below ``RANK_TOL`` times the largest counts as unidentifiable:
the data say nothing about that parameter combination, and whatever the
covariance shows there comes from the prior alone.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from factors.problem.normal_equations import triangular_factor
from factors.thresholds import RANK_TOL
from kinematics.geometry import parameter_names

if TYPE_CHECKING:
    from factors.problem.core import CalibrationProblem, State


def identifiability(
    jacobian: np.ndarray,
    n_weak: int = 3,
    n_terms: int = 4,
    names: tuple[str, ...] | None = None,
    prior_sigmas: np.ndarray | None = None,
    groups: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """Rank, condition number and weakest parameter combinations.

    Args:
        jacobian: (m, n) whitened, weighted measurement Jacobian (1/mm), or any R with the
            same ``R^T R`` (its triangular factor).
        n_weak: how many weakest directions to describe.
        n_terms: parameters named per direction (largest coefficients).
        names: the n parameter names (default: the 42- or 48-parameter layout).
        prior_sigmas, groups: (n,) prior 1-sigmas and prior groups: each weak direction then names the
            prior group that sets it (largest share of the prior information along it) and the prior's
            1-sigma along the direction.

    Returns:
        ``{"rank", "condition_number", "singular_values" (relative, descending),
        "weak_directions": [{"singular_value", "combination": [{"name", "coefficient"}]}]}``.
    """
    n_params = jacobian.shape[1]
    names = names or parameter_names(n_params)
    norms = np.linalg.norm(jacobian, axis=0)
    scaled = jacobian / np.where(norms > 0, norms, 1.0)
    _, s, Vt = np.linalg.svd(scaled, full_matrices=False)
    s_full = np.zeros(n_params)
    s_full[: s.size] = s
    top = s_full[0] if s_full[0] > 0 else 1.0
    relative = s_full / top
    rank = int(np.sum(relative > RANK_TOL))
    condition = float(top / s_full[-1]) if s_full[-1] > 0 else float("inf")
    if Vt.shape[0] < n_params:  # fewer rows than parameters: complete the basis
        _, _, Vt = np.linalg.svd(np.vstack([scaled, np.zeros((n_params - Vt.shape[0], n_params))]))
    weak = []
    for j in range(n_params - 1, max(n_params - 1 - n_weak, -1), -1):
        v = Vt[j] / np.where(norms > 0, norms, 1.0)
        v = v / np.linalg.norm(v)
        order = np.argsort(-np.abs(v))[:n_terms]
        entry: dict[str, Any] = {
            "singular_value": float(relative[j]),
            "combination": [{"name": names[k], "coefficient": round(float(v[k]), 4)} for k in order],
        }
        if prior_sigmas is not None and groups is not None:
            info = v**2 / prior_sigmas**2
            shares: dict[str, float] = {}
            for group, value in zip(groups, info, strict=True):
                shares[group] = shares.get(group, 0.0) + float(value)
            if sum(shares.values()) > 0:
                entry["prior"] = {"group": max(shares, key=shares.get), "sigma": float(1 / np.sqrt(info.sum()))}
        weak.append(entry)
    return {
        "rank": rank,
        "condition_number": condition,
        "singular_values": relative.tolist(),
        "weak_directions": weak,
    }


def describe_direction(direction: dict[str, Any]) -> str:
    """One-line text of a weak direction, e.g. ``+0.71 dp1z -0.70 dl1 (set by the length_offsets_mm prior)``."""
    parts = [f"{t['coefficient']:+.2f} {t['name']}" for t in direction["combination"]]
    prior = direction.get("prior")
    suffix = f" (prior {prior['group']}, {prior['sigma']:.3g} along it)" if prior else ""
    return " ".join(parts) + suffix


def problem_identifiability(problem: CalibrationProblem, state: State, weights: np.ndarray) -> dict[str, Any]:
    """:func:`identifiability` of a problem's parameters at ``state`` with component ``weights`` (N, 6).

    Registration unknowns (tracker frame) are eliminated first (the trailing block of
    a QR with their columns first), and the gauge's rows (and the ties of shared columns)
    are appended at the scale of the data columns: what is left unidentified is then what
    neither data nor the gauge's definition fix. Priors are excluded.
    """
    ev = problem.evaluate(state, want_jacobian=True)
    M = np.sqrt(weights)[:, :, None] * problem.W
    R = triangular_factor(M, ev.G, ev.P, pose_first=True)
    p = 0 if ev.P is None else ev.P.shape[2]
    R = R[p:, p:] if R.shape[0] > p else np.zeros((0, problem.n_params))
    columns = np.linalg.norm(R, axis=0)
    C = problem.frame_gauge_matrix()
    if C is not None:
        scale = np.median(columns[columns > 0]) if np.any(columns > 0) else 1.0
        R = np.vstack([R, C * scale / np.median(np.linalg.norm(C, axis=1))])
    for ties, _ in problem.tie_matrices():  # each tie as strong as the data on its columns: a definition
        R = np.vstack([R, ties * columns[None, :]])
    return identifiability(
        R, names=problem.layout.names, prior_sigmas=problem.prior_sigmas, groups=problem.layout.groups
    )
