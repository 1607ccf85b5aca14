"""Calibration drift: has the actuator changed between two calibrations?

With estimates ``a`` and ``b`` (42,) and their covariances, the difference
``d = b - a`` has covariance ``S = S_a + S_b`` if the two campaigns are
independent. The Mahalanobis distance ``d^T S^-1 d`` is chi-square with as many
degrees of freedom as ``S`` has well-determined directions; single parameters
changed significantly when ``|d_i| / sqrt(S_ii)`` exceeds the two-sided
Bonferroni-corrected 5 % quantile for 42 tests (z = 3.2).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import chi2, norm

from kinematics.errors import InputError
from kinematics.geometry import N_PARAMS, Geometry, parameter_names

FAMILY_ALPHA = 0.05
Z_SIGNIFICANT = float(norm.isf(FAMILY_ALPHA / (2 * N_PARAMS)))
RELATIVE_RANK_TOL = 1e-10


def _theta_and_cov(result: dict[str, Any], which: str) -> tuple[np.ndarray, np.ndarray, Geometry]:
    try:
        theta = np.array([p["value"] for p in result["parameters"]], dtype=float)
        cov = np.array(result["covariance"], dtype=float)
        nominal = Geometry.from_dict(result["nominal"], f"{which}.nominal")
    except (KeyError, TypeError, ValueError):
        raise InputError(which, "not a calibration Result document (parameters, covariance, nominal)") from None
    n = theta.size
    if n not in (N_PARAMS, N_PARAMS + 6) or cov.shape != (n, n) or not np.all(np.isfinite(cov)):
        raise InputError(which, "needs 42 (or 48) parameters and a finite covariance of that size")
    return theta, cov, nominal


def compare(result_a: dict[str, Any], result_b: dict[str, Any]) -> dict[str, Any]:
    """Drift from calibration A to calibration B (both Result documents, mm).

    Returns:
        ``{"mahalanobis", "dof", "p_value", "changed", "z_threshold", "significant": [names],
        "parameters": [{"name", "a", "b", "difference", "std", "z", "significant"}]}``; ``changed``
        is True when the p-value is below 5 %.

    Raises:
        InputError: when the documents are not Results or their nominal geometries differ.
    """
    a, cov_a, nominal_a = _theta_and_cov(result_a, "a")
    b, cov_b, nominal_b = _theta_and_cov(result_b, "b")
    if a.size != b.size:
        raise InputError("b.parameters", f"the calibrations use different models ({a.size} and {b.size} parameters)")
    names = parameter_names(a.size)
    if not (
        np.allclose(nominal_a.platform_joints, nominal_b.platform_joints)
        and np.allclose(nominal_a.base_joints, nominal_b.base_joints)
        and np.allclose(nominal_a.length_offsets, nominal_b.length_offsets)
    ):
        raise InputError("b.nominal", "the two calibrations start from different nominal geometries")
    d = b - a
    S = cov_a + cov_b
    evals, evecs = np.linalg.eigh(0.5 * (S + S.T))
    keep = evals > evals.max() * RELATIVE_RANK_TOL
    projected = evecs[:, keep].T @ d
    distance2 = float(np.sum(projected**2 / evals[keep]))
    dof = int(keep.sum())
    std = np.sqrt(np.clip(np.diag(S), 1e-300, None))
    z = d / std
    significant = np.abs(z) > Z_SIGNIFICANT
    p_value = float(chi2.sf(distance2, dof))
    return {
        "mahalanobis": float(np.sqrt(distance2)),
        "mahalanobis_squared": distance2,
        "dof": dof,
        "p_value": p_value,
        "changed": bool(p_value < FAMILY_ALPHA),
        "z_threshold": Z_SIGNIFICANT,
        "significant": [names[i] for i in np.flatnonzero(significant)],
        "parameters": [
            {
                "name": names[i],
                "a": float(a[i]),
                "b": float(b[i]),
                "difference": float(d[i]),
                "std": float(std[i]),
                "z": float(z[i]),
                "significant": bool(significant[i]),
            }
            for i in range(a.size)
        ],
    }
