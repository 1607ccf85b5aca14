"""Calibration drift: has the actuator changed between two calibrations, and where?

Two calibrations are compared through what they command: the leg lengths (mm)
each model commands for the same poses spread over the declared workspace (and
over the calibrated range of conditions for models with condition terms). With
``d = theta_b - theta_a`` and ``S = S_a + S_b`` (independent campaigns), the
command difference is ``dl = J d`` (``J`` the commands' Jacobian at model A) with
covariance ``J S J^T``; its chi-square over the well-determined directions is the
joint test, "significant" below ``DRIFT_ALPHA`` (1 %, :mod:`factors.thresholds` says
why). When a calibration learned its noise from its residuals, its covariance carries that estimate's sampling error,
and the statistic over its dof is referred to Fisher's F with the fits' residual
degrees of freedom as the denominator's (measured: a chi-square reference gave
9-12 % false alarms at a nominal 5 % for two base-frame campaigns of the
large-stroke preset).

Frame conventions. A base-frame calibration's frames are the measurement's; a
tracker-frame calibration's are fixed to the nominal joints (its gauge,
:mod:`factors.problem.tracker_frame`). Between the two, a rigid re-framing of the base
and of the platform (12 directions) changes the commands at a given pose
without any change of the machine, so when the conventions differ those
directions are removed (estimated as nuisance and projected out) and single
parameters are not compared. When both share a convention, the commands
compare directly and so do the parameters (z-scores, best-determined
combinations).

A change is *practical* when the mean commanded-pose change over the workspace
exceeds a threshold, by default the larger of the two calibrations' predicted
command errors: what their accuracy blocks predict (the covariance widened by the
model error their checks revealed), carried into the comparison by scaling each
covariance by its ratio of predicted to covariance figure, so that the test and the
threshold both see the revealed model error. ``changed`` requires both a
significant and a practical change, and two calibrations whose models describe
their data: when either accuracy block says it does not, the answer is "cannot
tell" with the reasons, never "changed" (a bumped tracker or an unmodelled effect
makes two calibrations of an unchanged machine differ). The answer says which
figure it used. Per leg, the likelihood ratio of "only this leg's length offset (and
scale) changed" names a slipped encoder (``attribution``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import chdtrc, fdtrc, ndtri

from factors.drift.commands import CommandSpace
from factors.result.document import CalibrationResult
from factors.thresholds import (
    DIVISION_FLOOR,
    DRIFT_ALPHA,
    DRIFT_DRAWS,
    DRIFT_POSES,
    FAMILY_ALPHA,
    RELATIVE_RANK_TOL,
    REST_ALPHA,
    ROUNDING,
)
from kinematics.errors import InputError
from kinematics.geometry import N_PARAMS, same_geometry


def z_significant(n_tests: int) -> float:
    """Two-sided Bonferroni-corrected 5 % threshold of |z| for ``n_tests`` parameters."""
    return float(-ndtri(FAMILY_ALPHA / (2 * n_tests)))


Z_SIGNIFICANT = z_significant(N_PARAMS)


def frame_convention(result: CalibrationResult) -> str:
    """``"tracker"`` (frames fixed to the nominal joints) or ``"base"`` (the measurement's frames)."""
    return "tracker" if result.registration is not None else "base"


@dataclass(frozen=True, kw_only=True)
class Drift:
    """The drift between two calibrations (mm, deg).

    Attributes:
        names: parameter names.
        a, b: (n,) the two estimates; difference ``b - a``.
        std: (n,) 1-sigma of the difference.
        frames: the two frame conventions; parameters are compared only when they agree.
        mahalanobis_squared: chi-square of the command difference over ``dof`` directions.
        p_value: its tail probability; ``significant_change`` below ``DRIFT_ALPHA``.
        z_threshold: |z| beyond which a single parameter is significant (same convention only).
        legs: per-leg likelihood-ratio tests; directions: best-determined parameter combinations.
        command_change: mean and max commanded-pose change over the workspace, with the noise-only mean.
        threshold: the practical thresholds (position mm, orientation deg) and their basis.
    """

    names: tuple[str, ...]
    a: np.ndarray
    b: np.ndarray
    std: np.ndarray
    frames: tuple[str, str]
    mahalanobis_squared: float
    dof: int
    p_value: float
    z_threshold: float
    legs: tuple[dict, ...] = ()
    directions: tuple[dict, ...] = ()
    command_change: dict = field(default_factory=dict)
    threshold: dict = field(default_factory=dict)
    inadequate: tuple[str, ...] = ()

    @property
    def cannot_tell(self) -> bool:
        """Either calibration's model fails its adequacy checks: a difference cannot be told from model error."""
        return bool(self.inadequate)

    @property
    def same_convention(self) -> bool:
        """Both calibrations define their frames the same way (parameters comparable)."""
        return self.frames[0] == self.frames[1]

    @property
    def difference(self) -> np.ndarray:
        """(n,) ``b - a``, mm."""
        return self.b - self.a

    @property
    def z(self) -> np.ndarray:
        """(n,) difference over its std."""
        return self.difference / self.std

    @property
    def significant_change(self) -> bool:
        """The joint test rejects "the commands did not change" at ``DRIFT_ALPHA``."""
        return bool(self.p_value < DRIFT_ALPHA)

    @property
    def above_threshold(self) -> bool:
        """The mean commanded-pose change exceeds the practical threshold (position or orientation)."""
        c, t = self.command_change, self.threshold
        return bool(c["position_mm"]["mean"] > t["position_mm"] or c["orientation_deg"]["mean"] > t["orientation_deg"])

    @property
    def changed(self) -> bool:
        """A significant change above the practical threshold, between two calibrations whose models describe their
        data."""
        return self.significant_change and self.above_threshold and not self.cannot_tell

    @property
    def verdict(self) -> str:
        """One sentence: changed or not, and why."""
        c, t = self.command_change, self.threshold
        move = f"{c['position_mm']['mean']:.3g} mm / {c['orientation_deg']['mean']:.3g} deg"
        limit = f"{t['position_mm']:.3g} mm / {t['orientation_deg']:.3g} deg ({t['basis']})"
        significance = f"p = {self.p_value:.2g}"
        if self.cannot_tell:
            return (
                f"cannot tell: {'; '.join(self.inadequate)}; the commands moved by {move} on average ({significance}), "
                "which that model error may explain: calibrate again with the effect modelled or removed"
            )
        if self.changed:
            return f"changed: the commands moved by {move} on average, significant ({significance}) and above {limit}"
        if self.significant_change:
            return f"no practical change: significant ({significance}) but {move} is within {limit}"
        return (
            f"no change: the command change of {move} is within what the two calibrations' noise gives ({significance})"
        )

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
        """Names of single parameters beyond ``z_threshold`` (same convention only)."""
        if not self.same_convention:
            return []
        return [self.names[i] for i in np.flatnonzero(np.abs(self.z) > self.z_threshold)]

    def to_dict(self) -> dict[str, Any]:
        """The drift document."""
        return {
            "changed": self.changed,
            "cannot_tell": self.cannot_tell,
            "cannot_tell_reasons": list(self.inadequate),
            "verdict": self.verdict,
            "significant_change": self.significant_change,
            "above_threshold": self.above_threshold,
            "practical_threshold": self.threshold,
            "comparison": _comparison_doc(self.frames, self.command_change.get("poses", 0)),
            "attribution": self.attribution,
            "legs": list(self.legs),
            "directions": list(self.directions) if self.same_convention else [],
            "command_change": self.command_change,
            "mahalanobis": float(np.sqrt(self.mahalanobis_squared)),
            "mahalanobis_squared": self.mahalanobis_squared,
            "dof": self.dof,
            "p_value": self.p_value,
            "z_threshold": self.z_threshold,
            "significant": self.significant,
            "parameters": self._parameters() if self.same_convention else [],
        }

    def _parameters(self) -> list[dict[str, Any]]:
        z, d = self.z, self.difference
        return [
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
        ]


def _comparison_doc(frames: tuple[str, str], n_poses: int) -> dict[str, Any]:
    same = frames[0] == frames[1]
    if frames == ("base", "base"):
        gauge = "both in the measurement's base frame: commands and parameters compared directly"
    else:
        gauge = (
            "a tracker-frame calibration's frames are fixed by convention (the nominal joints' centroid): what a "
            "rigid re-framing of base and platform explains (12 directions) is removed"
            + ("" if same else "; single parameters are not compared (the conventions differ)")
        )
    return {
        "frames": list(frames),
        "basis": f"commanded leg lengths at {n_poses} poses over the declared workspace",
        "gauge": gauge,
    }


def comparable(result_a: CalibrationResult, result_b: CalibrationResult) -> str | None:
    """Why two calibrations cannot be compared (a sentence), or None when they can."""
    if result_a.names != result_b.names:
        what = {r.n_params: ", ".join(r.layout.terms) or "no condition terms" for r in (result_a, result_b)}
        return (
            f"the calibrations estimate different models (A: {result_a.n_params} parameters, "
            f"{what[result_a.n_params]}; B: {result_b.n_params} parameters, {what[result_b.n_params]}): "
            "calibrate both with the same options (scale factors, condition terms)"
        )
    if result_a.layout.terms:
        ra, rb = result_a.conditions.reference, result_b.conditions.reference
        if not np.allclose(ra, rb, rtol=0, atol=ROUNDING):
            return (
                f"the calibrations have different reference conditions ({ra[0]:g} deg, {ra[1]:g} C and "
                f"{rb[0]:g} deg, {rb[1]:g} C): their length offsets hold the terms at different conditions. "
                "Calibrate both with the same reference conditions (or set them on the actuator's condition_defaults)"
            )
    for which, r in (("A", result_a), ("B", result_b)):
        if not np.all(np.isfinite(r.covariance)):
            return f"calibration {which} has no covariance (its information matrix was singular)"
    if not same_geometry(result_a.nominal, result_b.nominal):
        return "the two calibrations start from different nominal geometries"
    return None


def compare(
    result_a: CalibrationResult,
    result_b: CalibrationResult,
    threshold_mm: float | None = None,
    threshold_deg: float | None = None,
) -> Drift:
    """Drift from calibration A to calibration B (module docstring).

    Args:
        result_a, result_b: two calibrations of one actuator (any frame conventions).
        threshold_mm, threshold_deg: practical thresholds on the mean commanded-pose change; default
            the larger of the two calibrations' predicted command errors.

    Raises:
        InputError: when the calibrations are not comparable (:func:`comparable`).
    """
    reason = comparable(result_a, result_b)
    if reason is not None:
        raise InputError("calibrations", f"not comparable: {reason}")
    frames = (frame_convention(result_a), frame_convention(result_b))
    # a tracker-frame calibration's frames are a convention its data hardly see: compare modulo re-framing
    space = CommandSpace.of(result_a, result_b, DRIFT_POSES, gauge="tracker" in frames)
    d = result_b.theta - result_a.theta
    widen = (model_error_factor(result_a), model_error_factor(result_b))
    S = widen[0] ** 2 * result_a.covariance + widen[1] ** 2 * result_b.covariance
    test = space.test(d, S)
    legs = space.leg_attribution(test, result_a.layout, result_a.names)
    change = space.command_change(test, S, DRIFT_DRAWS)
    return Drift(
        names=result_a.names,
        a=result_a.theta,
        b=result_b.theta,
        std=np.sqrt(np.clip(np.diag(S), DIVISION_FLOOR, None)),
        frames=frames,
        mahalanobis_squared=test.chi2,
        dof=test.dof,
        p_value=_p_value(test.chi2, test.dof, _noise_dof(result_a) + _noise_dof(result_b)),
        z_threshold=z_significant(result_a.n_params),
        legs=legs,
        directions=_directions(d, S, result_a.names),
        command_change=change,
        threshold=space.threshold(result_a, result_b, threshold_mm, threshold_deg, widen),
        inadequate=_inadequate(result_a, result_b),
    )


def model_error_factor(result: CalibrationResult) -> float:
    """How much the accuracy block's predicted command error exceeds the covariance's (>= 1; 1 without a block):
    the factor by which the revealed model error widens the calibration's covariance in a comparison. The machine's
    repeatability (a trusted instrument spec) is left out: the learned noise, and with it the covariance, already
    carries that scatter, and it is no uncertainty of the parameters."""
    a = result.accuracy
    if a is None or not a.predicted_position_mm or not a.covariance_position_mm:
        return 1.0
    predicted_sq = a.predicted_position_mm**2 - (a.repeatability_mm or 0.0) ** 2
    return max(1.0, float(np.sqrt(max(predicted_sq, 0.0)) / a.covariance_position_mm))


def _inadequate(result_a: CalibrationResult, result_b: CalibrationResult) -> tuple[str, ...]:
    """One sentence per calibration whose accuracy block says its model does not describe its data."""
    out = []
    for which, r in (("A", result_a), ("B", result_b)):
        if r.accuracy is not None and r.accuracy.model_adequate is False:
            why = "; ".join(r.accuracy.reasons[:2]) or "its adequacy checks failed"
            out.append(f"calibration {which}'s model does not describe its data ({why})")
    return tuple(out)


def _noise_dof(result: CalibrationResult) -> float:
    """Residual degrees of freedom behind a learned noise estimate; infinite when the noise was declared."""
    if result.noise is None or not result.noise.learned:
        return float("inf")
    dof = (result.quality.checks if result.quality else {}).get("redundant_observations")
    return float(dof) if dof else float("inf")


def _p_value(chi2: float, dof: int, noise_dof: float) -> float:
    """Tail probability of the joint statistic: chi-square, or F(dof, noise_dof) with learned noise."""
    dof = max(dof, 1)
    if not np.isfinite(noise_dof):
        return float(chdtrc(dof, chi2))
    return float(fdtrc(dof, noise_dof, chi2 / dof))


def _directions(d: np.ndarray, S: np.ndarray, names, n: int = 5) -> tuple[dict, ...]:
    """The change along the best-determined parameter combinations, those with the largest |z| first."""
    evals, evecs = np.linalg.eigh(0.5 * (S + S.T))
    keep = evals > evals.max() * RELATIVE_RANK_TOL
    evals, evecs = evals[keep], evecs[:, keep]
    order = np.argsort(evals)[: n * 3]  # smallest variance: what the data fix best
    entries = []
    for j in order:
        v = evecs[:, j]
        top = np.argsort(-np.abs(v))[:3]
        entries.append(
            {
                "combination": " ".join(f"{v[k]:+.2f} {names[k]}" for k in top),
                "change": float(v @ d),
                "std": float(np.sqrt(evals[j])),
                "z": float(v @ d / np.sqrt(evals[j])),
            }
        )
    return tuple(sorted(entries, key=lambda e: -abs(e["z"]))[:n])
