"""The quality gate: is a calibration usable for commanding the actuator?

A calibration is *not usable* (the CLI exits with code 3, the job ends
``failed`` with its result and report kept, marked not usable) when one of
these *reasons* applies, unless the gate is switched off
(``options.quality_gate = false``; the reasons are then still reported):

* it rejected more than ``max_rejected_share`` of the pose components (the
  usual causes, angles in radians, positions in metres, poses in the tracker's
  frame, are tested and the likely one named);
* the pose set does not identify the model and no tolerance prior was declared;
* the solver did not stop by its tolerance at the optimum (``converged``);
* the data are worse than the noise model claims: the learned sigma of a group
  is above ``PLAUSIBLE_NOISE_RATIO`` times the declared one, or, with the
  declared noise kept (``estimate_noise`` false, or a method that does not learn
  it), the residuals are outside ``DECLARED_NOISE_FIT`` times the declared noise
  (the covariance, the outlier threshold and the priors' weight would all be off
  by that factor).

Data *better* than declared are usable when the noise is learned (a warning),
and so is a calibration with little redundancy (a warning naming what cannot be
checked). Every threshold is in :mod:`factors.thresholds`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from factors.options import CalibrationOptions
from factors.problem.core import CalibrationProblem
from factors.result.reader import ReadsBlock
from factors.result.schema import QualityPublic
from factors.solve.checks import median_nominal_residual, rigid_transform_explains, unit_mistake
from factors.solve.gauss_newton import Termination
from factors.solve.noise import NoiseEstimate
from factors.thresholds import (
    DECLARED_NOISE_FIT,
    MIN_REDUNDANT_OBSERVATIONS,
    PLAUSIBLE_NOISE_RATIO,
    REJECTED_WARNING_SHARE,
)


@dataclass(frozen=True, kw_only=True)
class Quality(ReadsBlock):
    """The gate's verdict.

    Attributes:
        usable: no reason below applies (or the gate is off).
        reasons: why not, one sentence each (also listed when the gate is off).
        rejected_share: share of pose components rejected as outliers.
        gate: whether the gate was applied.
    """

    schema: ClassVar[type] = QualityPublic  # the block's one definition
    where: ClassVar[str] = "quality"

    usable: bool
    reasons: tuple[str, ...] = ()
    rejected_share: float = 0.0
    gate: bool = True
    checks: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The ``quality`` block of a Result."""
        return {
            "usable": self.usable,
            "reasons": list(self.reasons),
            "rejected_share": self.rejected_share,
            "gate": self.gate,
            "checks": self.checks,
        }

    @classmethod
    def from_block(cls, block: QualityPublic, where: str) -> Quality:
        """The block of a validated ``quality`` block (:class:`QualityPublic`)."""
        return cls(
            usable=block.usable,
            reasons=tuple(block.reasons),
            rejected_share=block.rejected_share,
            gate=block.gate,
            checks=dict(block.checks),
        )


def likely_cause(problem: CalibrationProblem) -> str | None:
    """The usual mistake the data fit best, as a sentence, or None (the same test the input checks refuse with)."""
    session, geometry = problem.session, problem.nominal
    poses = problem.base_frame_poses(problem.initial_state())
    as_given = median_nominal_residual(geometry, session.leg_lengths, poses)
    found = unit_mistake(problem, poses)
    if found is not None:
        label, given, other = found
        return f"{label} (read that way the nominal's misfit varies by {other:.3g} mm instead of {given:.3g} mm)"
    if problem.frame == "base" and (after := rigid_transform_explains(session, as_given)) is not None:
        return (
            f'the poses look measured in another frame (a rigid transform fits to {after:.3g} mm): "frame": "tracker"'
        )
    return None


@dataclass(frozen=True)
class Evidence:
    """What the gate judges, gathered by the solver.

    Attributes:
        weights: (N, 6) the final component weights.
        rank: identified parameter combinations.
        termination: the LM stage's verdict (:class:`factors.solve.gauss_newton.Termination`).
        noise: declared and estimated noise.
        priors_declared: tolerance priors were declared (they may set what the data do not).
        variance_factor: a-posteriori sigma0^2 of the kept components (NaN without redundancy).
        dof: redundant observations (kept components minus free unknowns).
    """

    weights: np.ndarray
    rank: int
    termination: Termination
    noise: NoiseEstimate | None
    priors_declared: bool
    variance_factor: float
    dof: int


def assess(problem: CalibrationProblem, options: CalibrationOptions, evidence: Evidence) -> tuple[Quality, list[str]]:
    """The verdict on a finished calibration (module docstring), and the gate's warnings."""
    reasons: list[str] = []
    warnings: list[str] = []
    rejected = float(np.mean(evidence.weights == 0))
    if rejected > options.max_rejected_share:
        reason = (
            f"{100 * rejected:.0f} % of the pose components were rejected as outliers "
            f"(limit {100 * options.max_rejected_share:.0f} %)"
        )
        cause = likely_cause(problem)
        reasons.append(reason + (f": {cause}" if cause else ": re-measure or check the session"))
    elif rejected > REJECTED_WARNING_SHARE:
        warnings.append(f"{100 * rejected:.0f} % of the pose components were rejected as outliers")
    if evidence.rank < problem.n_params and not evidence.priors_declared:
        reasons.append(
            f"the pose set identifies only {evidence.rank} of {problem.n_params} parameter combinations and no "
            "tolerance prior was declared to set the rest: add well-spread poses or declare priors from the drawings"
        )
    if not evidence.termination.converged:
        reasons.append(f"the solver did not converge: {evidence.termination.message}")
    _noise_verdict(options, evidence, reasons, warnings)
    warnings += _redundancy_warnings(problem, evidence)
    checks = {
        "rejected_share": rejected,
        "rank": evidence.rank,
        "converged": evidence.termination.converged,
        "variance_factor": evidence.variance_factor,
        "redundant_observations": evidence.dof,
        "noise_ratio": evidence.noise.ratios() if evidence.noise is not None else {},
    }
    gate = options.quality_gate
    quality = Quality(
        usable=not reasons or not gate, reasons=tuple(reasons), rejected_share=rejected, gate=gate, checks=checks
    )
    return quality, warnings


def _noise_verdict(options: CalibrationOptions, evidence: Evidence, reasons: list[str], warnings: list[str]) -> None:
    """Data worse than the noise model claims: a reason; better than declared with the noise learned: a warning."""
    noise = evidence.noise
    if noise is not None and noise.learned:
        low, high = PLAUSIBLE_NOISE_RATIO
        for group, ratio in noise.ratios().items():
            if group in noise.fixed:
                continue
            if ratio > high:
                reasons.append(
                    f"the estimated {group} noise is {ratio:.3g} times the declared one (plausible up to {high:g}x): "
                    "the data are far worse than declared; check the instrument, the units, the frame, or errors "
                    "the model lacks"
                )
            elif ratio < low:
                warnings.append(
                    f"the estimated {group} noise is {ratio:.3g} times the declared one: the data are better than "
                    "declared (the learned noise is used); declare the instrument's real noise"
                )
        return
    vf = evidence.variance_factor
    if not np.isfinite(vf):
        return
    ratio = float(np.sqrt(max(vf, 0.0)))
    low, high = DECLARED_NOISE_FIT
    if not low <= ratio <= high:
        how = "larger" if ratio > high else "smaller"
        reasons.append(
            f"the declared noise does not fit the data: the residuals are {ratio:.3g} times the declared noise "
            f"(variance factor {vf:.3g} on {evidence.dof} redundant observations), {how} than the range "
            f"{low:.2g}-{high:g}x; the covariance, the outlier threshold and the priors' weight would be off by "
            "that factor. Declare the instrument's noise, or learn it (estimate_noise: true, method robust)"
            + ("; larger residuals can also be outliers, which method robust rejects" if how == "larger" else "")
        )


def _redundancy_warnings(problem: CalibrationProblem, evidence: Evidence) -> list[str]:
    """A warning when too few redundant observations remain to check the fit."""
    if evidence.dof >= MIN_REDUNDANT_OBSERVATIONS:
        return []
    return [
        f"only {max(evidence.dof, 0)} redundant observations ({int((evidence.weights > 0).sum())} kept pose "
        f"components for {problem.n_unknowns - problem.n_gauge} free unknowns; at least "
        f"{MIN_REDUNDANT_OBSERVATIONS} are needed): outliers cannot be detected, the noise cannot be learned and "
        "the residuals cannot check the accuracy. Measure more poses"
    ]
