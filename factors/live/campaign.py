"""A live campaign: after each measurement the estimate, the next poses, and whether to stop.

docs/live-campaign.md states the contract. One step (:func:`campaign_step`) takes every
sample measured so far and the previous solution, and answers:

* the estimate (:func:`factors.live.estimate.live_estimate`) with its predicted accuracy
  (:func:`factors.live.next_pose.predicted_accuracy`, the accuracy block's covariance figure at
  the learned noise) and the samples set aside as spoiled, each with the pose to measure again;
* the next ``batch`` poses (:func:`factors.live.next_pose.choose_poses`), the spoiled ones first;
* ``done`` and its ``reason``: the target reached, ``max_poses`` reached, or the target below
  what this noise allows within ``max_poses``. The target is judged only once the noise is
  learned from :data:`~factors.thresholds.LIVE_NOISE_REDUNDANCY` redundant observations, and
  on the prediction with the noise at its upper confidence limit
  (:data:`~factors.thresholds.LIVE_NOISE_CONFIDENCE`; the figure scales with the noise's sigma
  where the data outweigh the priors), so that a low draw of the learned noise does not stop early;
  the target is reached when that prediction is within it and one calibration's error (a draw
  from the covariance) is within :data:`~factors.thresholds.LIVE_TARGET_SLACK` times it with
  probability :data:`~factors.thresholds.LIVE_TARGET_PROBABILITY`.
  "Below what the noise allows" extrapolates the data's information per pose so far to
  ``max_poses`` (the priors kept as they are): the accuracy then still above the target, even
  with the noise at its lower confidence limit (and at the robust noise, when that is lower),
  judged from :data:`~factors.thresholds.LIVE_FLOOR_REDUNDANCY` redundant observations on.

Before any measurement (:func:`first_poses`): the smallest design that identifies the model with
:data:`~factors.thresholds.MIN_REDUNDANT_OBSERVATIONS` to spare (same criterion, priors' covariance), or ``batch``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import chdtri

from factors.live.estimate import LiveEstimate, live_estimate
from factors.live.next_pose import (
    ModelView,
    choose_poses,
    criterion_space,
    criterion_weight,
    predicted_accuracy,
    predicted_quantile,
    workspace_space,
)
from factors.live.plan import CampaignPlan
from factors.options import CalibrationOptions
from factors.problem.core import State
from factors.problem.priors import prior_sigmas_for
from factors.solve.pipeline import build_problem
from factors.thresholds import (
    LIVE_FLOOR_REDUNDANCY,
    LIVE_NOISE_CONFIDENCE,
    LIVE_NOISE_REDUNDANCY,
    LIVE_SUSPECT_LEVEL,
    LIVE_TARGET_PROBABILITY,
    LIVE_TARGET_SLACK,
    MIN_REDUNDANT_OBSERVATIONS,
    NOISE_RATIO_RANGE,
    ROUNDING,
)
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.parameters import N_LEGS, ParameterLayout
from kinematics.rotations import poses_rad_to_deg
from kinematics.session import Noise, Session

REACHED, MAX_POSES, NOISE_FLOOR = "target reached", "max_poses reached", "the target is below what this noise allows"
MODEL_LACKS = "the target needs a term the model lacks"
UNMEASURED, FIRST = "check the data", "measuring the first design"


@dataclass(frozen=True)
class CampaignStep:
    """One step's answer (module docstring).

    Attributes:
        n_samples: samples measured so far.
        estimate: the live estimate, or None while the samples cannot be solved yet.
        predicted_position_mm, predicted_orientation_deg: the predicted mean command error (mm, deg).
        basis: what the prediction rests on.
        next_poses: (k, 6) poses to measure next (mm, rad); empty when done.
        done: whether to stop; reason: why (or why not yet).
        poses_needed: samples the target needs at the learned noise (extrapolated), or None before it is judged.
        set_aside: indices of the samples judged suspect for the first time (asked again; left out of the estimate
            when beyond the outlier threshold).
    """

    n_samples: int
    estimate: LiveEstimate | None
    predicted_position_mm: float
    predicted_orientation_deg: float
    basis: str
    next_poses: np.ndarray
    done: bool
    reason: str
    poses_needed: int | None = None
    set_aside: tuple[int, ...] = field(default=())

    def summary(self) -> dict[str, Any]:
        """The JSON answer (mm, deg): docs/live-campaign.md, "The answer"."""
        est = self.estimate
        doc: dict[str, Any] = {
            "n_samples": self.n_samples,
            "predicted_position_mm": _finite(self.predicted_position_mm),
            "predicted_orientation_deg": _finite(self.predicted_orientation_deg),
            "basis": self.basis,
            "noise": None if est is None else est.noise.to_dict(),
            "noise_learned": bool(est is not None and est.noise_learned),
            "converged": None if est is None else bool(est.termination.converged),
            "outliers": [],
            "next_poses": poses_rad_to_deg(self.next_poses).tolist() if len(self.next_poses) else [],
            "done": self.done,
            "reason": self.reason,
            "poses_needed": self.poses_needed,
        }
        if est is not None:
            poses = poses_rad_to_deg(commanded_poses(est.problem.session, self.set_aside))
            doc["outliers"] = [
                {
                    "index": int(k),
                    "statistic": float(est.statistic[k]),
                    "pose": pose.tolist(),
                    "left_out": bool(est.set_aside[k]),
                    "suggestion": self._suggestion(int(k), est),
                }
                for k, pose in zip(self.set_aside, poses, strict=True)
            ]
        return doc

    def _suggestion(self, k: int, est: LiveEstimate) -> str:
        """What to do about suspect sample ``k``: measure it again (first among next_poses), or, once the campaign is
        done, nothing (a done campaign asks for no pose)."""
        where = "beyond" if est.set_aside[k] else "at the edge of"
        why = (
            f"its reading is {where} what the other samples and the noise allow (deletion statistic "
            f"{est.statistic[k]:.1f}, chi-square with 6 degrees of freedom)"
        )
        left_out = "; it is left out of the estimate" if est.set_aside[k] else ""
        if self.done:
            return f"sample {k}: {why}{left_out}; the campaign is done without measuring it again"
        return f"re-measure sample {k}'s pose (first among next_poses): {why}{left_out}"


def commanded_poses(session: Session, indices) -> np.ndarray:
    """(k, 6) the poses (mm, rad) the samples ``indices`` were commanded to: the nominal's forward kinematics of
    their legs, so that asking for one again commands the same legs (inside the declared stroke), whatever the
    spoiled reading said."""
    legs = session.leg_lengths[list(indices)]
    if len(legs) == 0:
        return np.zeros((0, 6))
    return forward_kinematics(session.geometry, legs).poses


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None  # JSON has no NaN: "not predicted yet" is null


def first_poses(
    plan: CampaignPlan,
    geometry: Geometry,
    noise: Noise,
    options: CalibrationOptions,
    frame: str,
    candidates: np.ndarray,
) -> CampaignStep:
    """The step before any measurement: the smallest identifying design (module docstring).

    Args:
        plan: targets, limits and batch.
        geometry: the nominal (its declared stroke and workspace bound the candidates).
        noise: the declared 1-sigma noise.
        options: calibration options (the priors' sigmas give the covariance the choice starts from).
        frame: ``"base"`` or ``"tracker"`` (the prediction modulo re-framing).
        candidates: (M, 6) candidate poses (mm, rad).

    Raises:
        InputError: when the options leave a parameter without a prior.
    """
    layout = ParameterLayout.for_terms(options.scale_factors, [])
    sigmas = prior_sigmas_for(layout, options)
    if sigmas is None or not np.all(np.isfinite(sigmas)):
        raise InputError(
            "options.prior_sigma_mm",
            "a live campaign needs priors on every parameter (mm): they keep the first steps well-posed",
        )
    covariance = np.diag(sigmas**2)
    view = ModelView(geometry, layout, np.zeros(layout.n_params))
    space = workspace_space(view, gauge=frame == "tracker")
    n0 = max(plan.batch, -(-(layout.n_params + MIN_REDUNDANT_OBSERVATIONS) // N_LEGS))
    Q = criterion_weight(criterion_space(view, gauge=frame == "tracker"), *plan.targets())
    poses, _ = choose_poses(geometry, candidates, covariance, Q, noise, 1.0, min(n0, plan.max_poses))
    position, orientation = predicted_accuracy(space, covariance)
    basis = "the priors alone (nothing measured yet)"
    return CampaignStep(0, None, position, orientation, basis, poses, False, FIRST)


def campaign_step(
    plan: CampaignPlan,
    session: Session,
    options: CalibrationOptions,
    start: State | None,
    candidates: np.ndarray,
    planned: np.ndarray,
    asked: Sequence[int] = (),
    new_from: int = 0,
) -> CampaignStep:
    """The step after the samples of ``session`` (module docstring).

    Args:
        plan: the campaign's targets and limits.
        session: every sample measured so far (the nominal geometry, the declared noise, the frame).
        options: the calibration options (priors; static model).
        start: the previous step's solution, or None.
        candidates: (M, 6) candidate poses (mm, rad) inside the declared limits.
        planned: (n0, 6) the first design (mm, rad): its rest is measured before any other pose is chosen.
        asked: samples an earlier answer asked to measure again (not asked twice).
        new_from: the first sample of this measurement: new samples are suspect beyond the
            :data:`~factors.thresholds.LIVE_SUSPECT_LEVEL` quantile, older ones (judged again with more data) only
            beyond the outlier threshold.
    """
    n = session.n_samples
    problem = build_problem(session, options)
    if n < len(planned) or n < problem.min_samples:
        rest = planned[n:] if n < len(planned) else planned[:0]
        return CampaignStep(n, None, np.nan, np.nan, "not yet: the first design is being measured", rest, False, FIRST)
    est = live_estimate(problem, start)
    view = ModelView(session.geometry, problem.layout, est.state.theta)
    space = workspace_space(view, gauge=problem.frame == "tracker")
    position, orientation = predicted_accuracy(space, est.covariance)
    learned = f"the noise learned from {est.redundancy:.0f} redundant observations"
    basis = f"the covariance at {learned if est.noise_learned else 'the declared noise (too few to learn it)'}"
    machine = est.machine_share(view.model)  # with a trusted instrument spec: the excess is the machine's
    if machine is not None:
        position, orientation = float(np.hypot(position, machine[0])), float(np.hypot(orientation, machine[1]))
        basis += f", and the machine's repeatability {machine[0]:.2g} mm (scatter beyond the trusted instrument spec)"
    set_aside = _suspects(est, asked, new_from)
    done, reason, needed = _verdict(plan, n, est, space, (position, orientation), machine)
    lacking = done and reason.startswith(REACHED) and est.lacking(options.pitch_lead_mm)
    if lacking:  # more poses cannot make up for these
        reason = f"{MODEL_LACKS} ({'; '.join(lacking)}): the covariance's prediction is within it, this effect is not"
    if done:
        return CampaignStep(n, est, position, orientation, basis, np.zeros((0, 6)), True, reason, needed, set_aside)
    remeasure = commanded_poses(session, set_aside[: plan.batch])
    k = min(plan.batch, plan.max_poses - n) - len(remeasure)
    chosen = np.zeros((0, 6))
    if k > 0:
        Q = criterion_weight(criterion_space(view, gauge=problem.frame == "tracker"), *plan.targets())
        chosen, _ = choose_poses(session.geometry, candidates, est.covariance, Q, session.noise, est.variance_factor, k)
    next_poses = np.concatenate([remeasure, chosen])
    return CampaignStep(n, est, position, orientation, basis, next_poses, False, reason, needed, set_aside)


def _suspects(est: LiveEstimate, asked: Sequence[int], new_from: int) -> tuple[int, ...]:
    """Samples to ask for again: new ones beyond the suspect level, any beyond the outlier threshold, none twice."""
    suspect = est.set_aside | (est.statistic > chdtri(6, 1.0 - LIVE_SUSPECT_LEVEL))
    suspect[:new_from] = est.set_aside[:new_from]
    suspect[list(asked)] = False
    return tuple(int(k) for k in np.flatnonzero(suspect))


def _early_stop(plan: CampaignPlan, n: int, est: LiveEstimate, machine) -> tuple[bool, str, int | None] | None:
    """The verdict before the target is judged: the noise still being learned, residuals far below the declared
    noise, or a machine repeatability above the target; None when the target is to be judged."""
    targets = plan.targets()
    if est.redundancy < LIVE_NOISE_REDUNDANCY:
        if n >= plan.max_poses:
            return True, f"{MAX_POSES} ({plan.max_poses}) before the noise could be learned", None
        return (
            False,
            f"learning the noise ({est.redundancy:.0f} of {LIVE_NOISE_REDUNDANCY} redundant observations)",
            None,
        )
    if est.variance_factor <= NOISE_RATIO_RANGE[0] ** 2 * (1 + ROUNDING):
        return (
            True,
            (
                f"{UNMEASURED}: the residuals are {1 / NOISE_RATIO_RANGE[0]:g} times below the declared noise or more; "
                "poses computed from the commands are not measurements (the finished calibration refuses them)"
            ),
            None,
        )
    if machine is not None and any(t is not None and m >= t for m, t in zip(machine, targets, strict=True)):
        return (
            True,
            (
                f"{NOISE_FLOOR}: the machine's repeatability ({machine[0]:.2g} mm, {machine[1]:.2g} deg mean: "
                "scatter beyond the trusted instrument spec, in every command) is above the target whatever the "
                "number of poses; model the leg error (backlash, pitch) or relax the target"
            ),
            None,
        )
    return None


def _verdict(
    plan: CampaignPlan, n: int, est: LiveEstimate, space, predicted, machine: tuple[float, float] | None = None
) -> tuple[bool, str, int | None]:
    """(done, reason, poses needed) of the module docstring; ``machine``: repeatability (mm, deg) or None."""
    early = _early_stop(plan, n, est, machine)
    if early is not None:
        return early
    targets = plan.targets()
    upper = float(np.sqrt(est.redundancy / chdtri(est.redundancy, LIVE_NOISE_CONFIDENCE)))
    quantile = predicted_quantile(space, est.covariance, LIVE_TARGET_PROBABILITY)
    if machine is not None:
        quantile = tuple(float(np.hypot(q, m)) for q, m in zip(quantile, machine, strict=True))
    if all(
        t is None or (upper * p <= t and upper * q <= LIVE_TARGET_SLACK * t)
        for p, q, t in zip(predicted, quantile, targets, strict=True)
    ):
        return (
            True,
            (
                f"{REACHED}: at the noise's {LIVE_NOISE_CONFIDENCE:.0%} upper limit the predicted error is within the "
                f"target, and within {LIVE_TARGET_SLACK:g}x it with {LIVE_TARGET_PROBABILITY:.0%} probability"
            ),
            n,
        )
    needed = _poses_needed(plan, n, est, space)
    if n >= plan.max_poses:
        return (
            True,
            f"{MAX_POSES} ({plan.max_poses}): the target needs about {needed} poses at the learned noise",
            needed,
        )
    # the stop is judged with the noise at its lower confidence limit: a noise learned high (a few spoiled readings
    # among few samples) must not end a campaign that could still reach its target
    if est.redundancy < LIVE_FLOOR_REDUNDANCY:  # too early to extrapolate to max_poses
        return False, f"measuring: the target needs about {needed} poses at the learned noise", needed
    lower = float(chdtri(est.redundancy, 1.0 - LIVE_NOISE_CONFIDENCE) / est.redundancy)
    robust = est.variance_factor / est.robust_variance_factor  # spoiled readings not yet set aside: the robust noise
    if needed > plan.max_poses and _poses_needed(plan, n, est, space, lower * max(robust, 1.0)) > plan.max_poses:
        return (
            True,
            (
                f"{NOISE_FLOOR} within max_poses = {plan.max_poses}: at the learned noise "
                f"({est.noise.position_mm:.3g} mm, {est.noise.orientation_deg:.3g} deg) it needs about "
                f"{needed} poses, and more than max_poses even at the noise's {LIVE_NOISE_CONFIDENCE:.0%} lower limit"
            ),
            needed,
        )
    return False, f"measuring: the target needs about {needed} poses at the learned noise", needed


def _poses_needed(plan: CampaignPlan, n: int, est: LiveEstimate, space, information_scale: float = 1.0) -> int:
    """Samples at which the data's information per sample so far (times ``information_scale``: the learned noise's
    variance over an assumed one), extrapolated, meets the targets."""
    problem = est.problem
    P = problem.prior_information
    data = est.data_information * information_scale

    def meets(m: float) -> bool:
        S = np.linalg.inv(data * (m / n) + P)[: problem.n_params, : problem.n_params]
        return all(t is None or p <= t for p, t in zip(predicted_accuracy(space, S), plan.targets(), strict=True))

    low, high = n, max(2 * n, plan.max_poses + 1)
    if not meets(high):
        return high
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (low, mid) if meets(mid) else (mid, high)
    return high
