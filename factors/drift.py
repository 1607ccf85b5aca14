"""Calibration drift: has the actuator changed between two calibrations, and where?

With estimates ``a`` and ``b`` (n,) and their covariances, the difference
``d = b - a`` has covariance ``S = S_a + S_b`` if the two campaigns are
independent. The Mahalanobis distance ``d^T S^-1 d`` is chi-square with as many
degrees of freedom as ``S`` has well-determined directions; single parameters
changed significantly when ``|d_i| / sqrt(S_ii)`` exceeds the two-sided
Bonferroni-corrected 5 % quantile for n tests (z = 3.2 for 42).

Single parameters are confounded (``dl_i`` with ``db_iz`` and ``dp_iz``), so the
change is also given where it means something: per leg, the likelihood ratio of
"only this leg's length offset (and scale) changed" against "no change" (a
slipped encoder is named by its leg); the change along the best-determined
parameter combinations with their z-scores; and the change of the commanded
pose over the workspace, beside what the two calibrations' own noise alone
would give (``noise_mean``).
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
REST_ALPHA = 0.01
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
    legs: tuple[dict, ...] = ()
    directions: tuple[dict, ...] = ()
    command_change: dict | None = None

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
    def attribution(self) -> dict | None:
        """The leg whose offset (and scale) explains the change best.

        ``explains``: its change is significant against "no change" (likelihood ratio at 5 %) and what
        it leaves is consistent with no change (chi-square at 1 %: a goodness-of-fit check, looser
        so that a covariance a few per cent too small does not hide the culprit).
        """
        if not self.legs:
            return None
        best = max(self.legs, key=lambda leg: leg["likelihood_ratio"])
        return {**best, "explains": bool(best["p_value"] < FAMILY_ALPHA and best["p_rest"] >= REST_ALPHA)}

    @property
    def significant(self) -> list[str]:
        """Names of single parameters beyond ``z_threshold``."""
        return [self.names[i] for i in np.flatnonzero(np.abs(self.z) > self.z_threshold)]

    def to_dict(self) -> dict[str, Any]:
        """The drift document."""
        z, d = self.z, self.difference
        return {
            "attribution": self.attribution,
            "legs": list(self.legs),
            "directions": list(self.directions),
            "command_change": self.command_change,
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


def _check_same_reference(result_a: CalibrationResult, result_b: CalibrationResult) -> None:
    """Models with condition terms compare only at the same reference conditions (their offsets are there)."""
    if not result_a.layout.terms:
        return
    ra, rb = result_a.conditions.reference, result_b.conditions.reference
    if not np.allclose(ra, rb, rtol=0, atol=1e-9):
        raise InputError(
            "b.conditions.reference",
            f"the calibrations have different reference conditions ({ra[0]:g} deg, {ra[1]:g} C and {rb[0]:g} deg, "
            f"{rb[1]:g} C): their length offsets hold the terms at different conditions. Calibrate both with the "
            "same options.reference_conditions (or set them on the actuator's condition_defaults)",
        )


def compare(result_a: CalibrationResult, result_b: CalibrationResult) -> Drift:
    """Drift from calibration A to calibration B.

    Raises:
        InputError: when the models differ (or their condition terms' reference conditions), a covariance is
            not finite, or the nominal geometries differ.
    """
    if result_a.names != result_b.names:
        raise InputError(
            "b.parameters",
            f"the calibrations use different models ({result_a.n_params} and {result_b.n_params} parameters)",
        )
    _check_same_reference(result_a, result_b)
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
    S_pinv = (evecs[:, keep] / evals[keep]) @ evecs[:, keep].T
    return Drift(
        names=result_a.names,
        a=result_a.theta,
        b=result_b.theta,
        std=std,
        mahalanobis_squared=distance2,
        dof=dof,
        p_value=float(chdtrc(dof, distance2)),
        z_threshold=z_significant(result_a.n_params),
        legs=_leg_attribution(d, S_pinv, result_a, distance2, dof),
        directions=_directions(d, evals[keep], evecs[:, keep], result_a.names),
        command_change=_command_change(result_a, d, S),
    )


def _leg_attribution(d, S_pinv, result: CalibrationResult, distance2: float, dof: int) -> tuple[dict, ...]:
    """Per leg: how well a change of its length offset (and scale) alone explains ``d`` (likelihood ratio)."""
    layout = result.layout
    out = []
    for i in range(6):
        columns = [layout.per_leg * i + layout.column("dl")]
        if layout.scale_factors:
            columns.append(layout.per_leg * i + layout.column("ds"))
        J = np.eye(d.size)[:, columns]
        info = J.T @ S_pinv @ J
        beta = np.linalg.solve(info, J.T @ S_pinv @ d)
        lr = float(beta @ info @ beta)
        rest = max(distance2 - lr, 0.0)
        out.append(
            {
                "leg": i + 1,
                "change": {result.names[c]: float(b) for c, b in zip(columns, beta, strict=True)},
                "std": {
                    result.names[c]: float(s)
                    for c, s in zip(columns, np.sqrt(np.diag(np.linalg.inv(info))), strict=True)
                },
                "likelihood_ratio": lr,
                "p_value": float(chdtrc(len(columns), lr)),
                "p_rest": float(chdtrc(max(dof - len(columns), 1), rest)),
            }
        )
    return tuple(out)


def _directions(d, evals, evecs, names, n: int = 5) -> tuple[dict, ...]:
    """The change along the best-determined parameter combinations, those with the largest |z| first."""
    order = np.argsort(evals)[: max(n * 3, n)]  # smallest variance: what the data fix best
    entries = []
    for j in order:
        v = evecs[:, j]
        z = float(v @ d / np.sqrt(evals[j]))
        top = np.argsort(-np.abs(v))[:3]
        entries.append(
            {
                "combination": " ".join(f"{v[k]:+.2f} {names[k]}" for k in top),
                "change": float(v @ d),
                "std": float(np.sqrt(evals[j])),
                "z": z,
            }
        )
    return tuple(sorted(entries, key=lambda e: -abs(e["z"]))[:n])


def _command_change(result: CalibrationResult, d, S, n_poses: int = 200, draws: int = 500) -> dict | None:
    """The change as commanded-pose error over the workspace (mm, deg): mean, max, and the mean's 1-sigma."""
    from kinematics.bound import pose_sensitivity
    from kinematics.simulate import workspace_poses

    layout = result.layout
    kinematic = np.array([k % layout.per_leg < 7 for k in range(layout.n_params)])
    poses = workspace_poses(result.nominal, n_poses)
    sens = pose_sensitivity(result.model, poses)  # (N, 6, 42)
    dq = sens @ d[kinematic]

    def figures(change):
        pos = np.linalg.norm(change[..., :3], axis=-1)
        ang = np.rad2deg(np.linalg.norm(change[..., 3:], axis=-1))
        return pos, ang

    pos, ang = figures(dq)
    cov = S[np.ix_(kinematic, kinematic)]
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    noise = np.random.default_rng(1).standard_normal((draws, w.size)) @ (V * np.sqrt(np.clip(w, 0, None))).T
    mc_pos, mc_ang = figures(np.einsum("nij,dj->dni", sens, noise))
    return {
        "position_mm": {"mean": float(pos.mean()), "max": float(pos.max()), "noise_mean": float(mc_pos.mean())},
        "orientation_deg": {"mean": float(ang.mean()), "max": float(ang.max()), "noise_mean": float(mc_ang.mean())},
        "poses": n_poses,
    }
