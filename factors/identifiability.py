"""Identifiability of the 42 (or 48) parameters from a pose set.

SVD of the whitened, weighted measurement Jacobian (priors excluded) with each
column scaled to unit norm, so that the figures do not depend on units. A
singular value below ``RANK_TOL`` times the largest counts as unidentifiable:
the data say nothing about that parameter combination, and whatever the
covariance shows there comes from the prior alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from kinematics.geometry import parameter_names

RANK_TOL = 1e-8
# Directions this weak are identifiable but hardly: flagged in warnings.
WEAK_TOL = 1e-4


def identifiability(jacobian: np.ndarray, n_weak: int = 3, n_terms: int = 4) -> dict[str, Any]:
    """Rank, condition number and weakest parameter combinations.

    Args:
        jacobian: (m, n) whitened, weighted measurement Jacobian (1/mm), n = 42 or 48.
        n_weak: how many weakest directions to describe.
        n_terms: parameters named per direction (largest coefficients).

    Returns:
        ``{"rank", "condition_number", "singular_values" (relative, descending),
        "weak_directions": [{"singular_value", "combination": [{"name", "coefficient"}]}]}``.
    """
    n_params = jacobian.shape[1]
    names = parameter_names(n_params)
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
        weak.append(
            {
                "singular_value": float(relative[j]),
                "combination": [{"name": names[k], "coefficient": round(float(v[k]), 4)} for k in order],
            }
        )
    return {
        "rank": rank,
        "condition_number": condition,
        "singular_values": relative.tolist(),
        "weak_directions": weak,
    }


def describe_direction(direction: dict[str, Any]) -> str:
    """One-line text of a weak direction, e.g. ``0.71 dp1z - 0.70 dl1``."""
    parts = [f"{t['coefficient']:+.2f} {t['name']}" for t in direction["combination"]]
    return " ".join(parts)
