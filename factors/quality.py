"""The quality gate: is a calibration usable for commanding the actuator?

A calibration that throws most of its data away, cannot identify what the
model needs (with no declared tolerance prior doing the work), did not
converge, or whose noise estimate is far from what was declared, is *not
usable*: the CLI exits with code 3, the job ends ``failed`` (its result and
report are kept, marked not usable), unless the gate is switched off
(``options.quality_gate = false``, the reasons are then still reported).
When most components are rejected the gate also tests the usual causes
(angles in radians, positions in metres, poses in the tracker's frame) and
names the likely one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from factors.checks import median_nominal_residual, rigid_transform_explains
from factors.noise import NoiseEstimate
from factors.options import CalibrationOptions
from factors.problem import CalibrationProblem

PLAUSIBLE_NOISE_RATIO = (0.1, 10.0)


@dataclass(frozen=True)
class Quality:
    """The gate's verdict.

    Attributes:
        usable: no reason below applies (or the gate is off).
        reasons: why not, one sentence each (also listed when the gate is off).
        rejected_share: share of pose components rejected as outliers.
        gate: whether the gate was applied.
    """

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
    def from_dict(cls, doc: dict[str, Any]) -> Quality:
        """Read a ``quality`` block."""
        return cls(
            bool(doc.get("usable", True)),
            tuple(doc.get("reasons") or ()),
            float(doc.get("rejected_share") or 0.0),
            bool(doc.get("gate", True)),
            dict(doc.get("checks") or {}),
        )


def likely_cause(problem: CalibrationProblem) -> str | None:
    """The usual mistake the data fit best, as a sentence, or None."""
    session, geometry = problem.session, problem.nominal
    poses = problem.base_frame_poses(problem.initial_state())
    as_given = median_nominal_residual(geometry, session.leg_lengths, poses)
    options = (
        ("the angles are probably in radians, not degrees", np.r_[1, 1, 1, 180 / np.pi * np.ones(3)]),
        ("the positions are probably in metres, not millimetres", np.r_[1e3, 1e3, 1e3, 1, 1, 1]),
    )
    best = None
    for label, scale in options:
        other = median_nominal_residual(geometry, session.leg_lengths, poses * scale)
        if other < 0.7 * as_given and (best is None or other < best[1]):
            best = (f"{label} (read that way the nominal fits to {other:.3g} mm instead of {as_given:.3g} mm)", other)
    if best is not None:
        return best[0]
    if problem.frame == "base" and (after := rigid_transform_explains(session, as_given)) is not None:
        return (
            f'the poses look measured in another frame (a rigid transform fits to {after:.3g} mm): "frame": "tracker"'
        )
    return None


def assess(
    problem: CalibrationProblem,
    options: CalibrationOptions,
    weights: np.ndarray,
    rank: int,
    converged: bool,
    noise: NoiseEstimate | None,
    priors_declared: bool,
) -> Quality:
    """The verdict on a finished calibration (see the module docstring)."""
    reasons = []
    rejected = float(np.mean(weights == 0))
    if rejected > options.max_rejected_share:
        reason = (
            f"{100 * rejected:.0f} % of the pose components were rejected as outliers "
            f"(limit {100 * options.max_rejected_share:.0f} %)"
        )
        cause = likely_cause(problem)
        reasons.append(reason + (f": {cause}" if cause else ": re-measure or check the session"))
    if rank < problem.n_params and not priors_declared:
        reasons.append(
            f"the pose set identifies only {rank} of {problem.n_params} parameter combinations and no tolerance "
            "prior was declared to set the rest: add well-spread poses or declare priors from the drawings"
        )
    if not converged:
        reasons.append("the solver did not converge")
    if noise is not None and noise.learned:
        for group, ratio in noise.ratios().items():
            if not PLAUSIBLE_NOISE_RATIO[0] <= ratio <= PLAUSIBLE_NOISE_RATIO[1]:
                reasons.append(
                    f"the estimated {group} noise is {ratio:.3g} times the declared one: the data or the declared "
                    "noise are far from plausible"
                )
    checks = {"rejected_share": rejected, "rank": rank, "converged": converged}
    gate = options.quality_gate
    return Quality(
        usable=not reasons or not gate, reasons=tuple(reasons), rejected_share=rejected, gate=gate, checks=checks
    )
