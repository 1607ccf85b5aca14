"""Calibration drift: has the actuator changed between two calibrations?

With estimates ``a`` and ``b`` (n,) and their covariances, the difference
``d = b - a`` has covariance ``S = S_a + S_b`` if the two campaigns are
independent. The Mahalanobis distance ``d^T S^-1 d`` is chi-square with as many
degrees of freedom as ``S`` has well-determined directions; single parameters
changed significantly when ``|d_i| / sqrt(S_ii)`` exceeds the two-sided
Bonferroni-corrected 5 % quantile for n tests (z = 3.2 for 42).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import chdtrc, ndtri

from factors.result import CalibrationResult
from kinematics.errors import InputError
from kinematics.geometry import N_PARAMS

FAMILY_ALPHA = 0.05
RELATIVE_RANK_TOL = 1e-10


def z_significant(n_tests: int) -> float:
    """Two-sided Bonferroni-corrected 5 % threshold of |z| for ``n_tests`` parameters."""
    return float(-ndtri(FAMILY_ALPHA / (2 * n_tests)))


Z_SIGNIFICANT = z_significant(N_PARAMS)


@dataclass(frozen=True)
class Drift:
    """The drift between two calibrations (mm).

    Attributes:
        names: parameter names.
        a, b: (n,) the two estimates; difference ``b - a``.
        std: (n,) 1-sigma of the difference.
        mahalanobis_squared: ``d^T S^+ d`` over ``dof`` well-determined directions.
        p_value: chi-square tail probability; ``changed`` when below 5 %.
        z_threshold: |z| beyond which a single parameter is significant.
    """

    names: tuple[str, ...]
    a: np.ndarray
    b: np.ndarray
    std: np.ndarray
    mahalanobis_squared: float
    dof: int
    p_value: float
    z_threshold: float

    @property
    def difference(self) -> np.ndarray:
        """(n,) ``b - a``, mm."""
        return self.b - self.a

    @property
    def z(self) -> np.ndarray:
        """(n,) difference over its std."""
        return self.difference / self.std

    @property
    def changed(self) -> bool:
        """True when the joint test rejects "no change" at 5 %."""
        return bool(self.p_value < FAMILY_ALPHA)

    @property
    def significant(self) -> list[str]:
        """Names of single parameters beyond ``z_threshold``."""
        return [self.names[i] for i in np.flatnonzero(np.abs(self.z) > self.z_threshold)]

    def to_dict(self) -> dict[str, Any]:
        """The drift document."""
        z, d = self.z, self.difference
        return {
            "mahalanobis": float(np.sqrt(self.mahalanobis_squared)),
            "mahalanobis_squared": self.mahalanobis_squared,
            "dof": self.dof,
            "p_value": self.p_value,
            "changed": self.changed,
            "z_threshold": self.z_threshold,
            "significant": self.significant,
            "parameters": [
                {
                    "name": self.names[i],
                    "a": float(self.a[i]),
                    "b": float(self.b[i]),
                    "difference": float(d[i]),
                    "std": float(self.std[i]),
                    "z": float(z[i]),
                    "significant": bool(abs(z[i]) > self.z_threshold),
                }
                for i in range(self.a.size)
            ],
        }


def compare(result_a: CalibrationResult, result_b: CalibrationResult) -> Drift:
    """Drift from calibration A to calibration B.

    Raises:
        InputError: when the models differ, a covariance is not finite, or the nominal geometries differ.
    """
    if result_a.names != result_b.names:
        raise InputError(
            "b.parameters",
            f"the calibrations use different models ({result_a.n_params} and {result_b.n_params} parameters)",
        )
    for which, r in (("a", result_a), ("b", result_b)):
        if not np.all(np.isfinite(r.covariance)):
            raise InputError(f"{which}.covariance", "needs a finite covariance")
    na, nb = result_a.nominal, result_b.nominal
    if not (
        np.allclose(na.platform_joints, nb.platform_joints)
        and np.allclose(na.base_joints, nb.base_joints)
        and np.allclose(na.length_offsets, nb.length_offsets)
    ):
        raise InputError("b.nominal", "the two calibrations start from different nominal geometries")
    d = result_b.theta - result_a.theta
    S = result_a.covariance + result_b.covariance
    evals, evecs = np.linalg.eigh(0.5 * (S + S.T))
    keep = evals > evals.max() * RELATIVE_RANK_TOL
    projected = evecs[:, keep].T @ d
    distance2 = float(np.sum(projected**2 / evals[keep]))
    dof = int(keep.sum())
    std = np.sqrt(np.clip(np.diag(S), 1e-300, None))
    return Drift(
        names=result_a.names,
        a=result_a.theta,
        b=result_b.theta,
        std=std,
        mahalanobis_squared=distance2,
        dof=dof,
        p_value=float(chdtrc(dof, distance2)),
        z_threshold=z_significant(result_a.n_params),
    )
