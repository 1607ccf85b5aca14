"""What a live campaign predicts and which poses it asks for next (docs/live-campaign.md, "The next poses").

The predicted accuracy is the accuracy block's covariance figure (:mod:`factors.accuracy.adequacy`):
the mean command error over :data:`~factors.thresholds.ACCURACY_POSES` seeded workspace
poses of :data:`~factors.thresholds.ACCURACY_DRAWS` draws from the parameters' covariance,
less what a re-framing explains for tracker-frame data (:class:`factors.drift.commands.CommandSpace`).

The next poses minimise, one at a time (greedy), the expected squared command error
``trace(Q S)`` after the pose is measured: ``S`` (n, n) the covariance at the learned noise,
``Q = mean_m S_m^T S_m / target^2`` from the pose sensitivity ``S_m`` (6, n) of other
workspace poses than the prediction's (:func:`criterion_space`) (position rows over the
position target, orientation rows over the orientation target). Each candidate adds the
information ``A^T A / s2`` of its whitened leg Jacobian
(:func:`kinematics.design.information_blocks`, at the declared noise, scaled by the variance
factor) through the rank-6 update of :func:`kinematics.design.criterion_gains`.
The candidates (:func:`kinematics.design.candidate_poses`) lie inside the declared workspace
and every leg inside the declared stroke. In the tracker frame the registration is taken
as known for the choice (the parameters' marginal covariance), which ignores what a pose
tells of the registration: a choice, not a claim.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factors.drift.commands import CommandSpace
from factors.thresholds import ACCURACY_DRAWS, ACCURACY_POSES
from kinematics.design import add_block, candidate_poses, criterion_gains, information_blocks
from kinematics.geometry import Geometry, workspace_for
from kinematics.parameters import ParameterLayout
from kinematics.session import Noise

N_CANDIDATES = 2000  # candidate poses the next ones are chosen from (seeded, inside stroke and workspace)
# The criterion's workspace poses: more than the prediction's and drawn apart from them. Measured: with the
# prediction's own 200 poses, a 17-pose campaign's realised error came out 1.1-1.8x its prediction.
CRITERION_POSES, CRITERION_SEED = 500, 7


@dataclass(frozen=True)
class ModelView:
    """The model a campaign's space is built at: what :class:`CommandSpace` reads of a result.

    Attributes:
        nominal: the nominal geometry; layout: the parameter layout; theta: (n_params,) the estimate (mm);
        model: the nominal with the estimate applied.
    """

    nominal: Geometry
    layout: ParameterLayout
    theta: np.ndarray

    @property
    def model(self) -> Geometry:
        """The nominal with the estimate's static parameters applied (mm)."""
        return self.nominal.with_parameters(self.layout.static_part(self.theta))


def workspace_space(view: ModelView, gauge: bool, n_poses: int = ACCURACY_POSES, seed: int = 0) -> CommandSpace:
    """The command space of ``view`` at ``n_poses`` seeded workspace poses (default: the accuracy block's);
    ``gauge``: remove re-framings (tracker-frame data)."""
    return CommandSpace.of(view, view, n_poses, gauge, seed)  # a static model: no conditions to draw


def predicted_accuracy(space: CommandSpace, covariance: np.ndarray) -> tuple[float, float]:
    """(mean position mm, mean orientation deg) command error over the workspace of ``covariance`` (n, n)."""
    return space.predicted_error(covariance, ACCURACY_DRAWS)


def predicted_quantile(space: CommandSpace, covariance: np.ndarray, level: float) -> tuple[float, float]:
    """(position mm, orientation deg): the ``level`` quantile over parameter draws from ``covariance`` (n, n) of
    the draw's mean command error over the workspace (what one calibration's error may come out as)."""
    position, orientation = space.predicted_errors(covariance, ACCURACY_DRAWS)
    return float(np.quantile(position.mean(axis=1), level)), float(np.quantile(orientation.mean(axis=1), level))


def criterion_space(view: ModelView, gauge: bool) -> CommandSpace:
    """The space the next poses are chosen in: :data:`CRITERION_POSES` workspace poses drawn apart from the
    prediction's (a design fitted to the very poses it is judged at would flatter its prediction)."""
    return workspace_space(view, gauge, CRITERION_POSES, CRITERION_SEED)


def criterion_weight(space: CommandSpace, target_mm: float | None, target_deg: float | None) -> np.ndarray:
    """(n, n) ``Q`` of the module docstring: the mean squared command error per target squared."""
    n = space.J.shape[1]
    S = space.pose_sensitivity.reshape(-1, 6, n)
    Q = np.zeros((n, n))
    if target_mm is not None:
        Q += np.einsum("mki,mkj->ij", S[:, :3], S[:, :3]) / len(S) / target_mm**2
    if target_deg is not None:
        S_deg = np.rad2deg(S[:, 3:])
        Q += np.einsum("mki,mkj->ij", S_deg, S_deg) / len(S) / target_deg**2
    return Q


def campaign_candidates(geometry: Geometry, seed: int = 0) -> np.ndarray:
    """(M, 6) candidate poses (mm, rad), :data:`N_CANDIDATES` of them inside the declared workspace and stroke.

    Raises:
        ValueError: when fewer than one candidate lies inside the limits.
    """
    poses = candidate_poses(geometry, workspace_for(geometry), N_CANDIDATES, 1.0, None, seed)
    if len(poses) == 0:
        raise ValueError("geometry: no pose of the declared workspace keeps every leg inside the declared stroke")
    return poses


def choose_poses(
    geometry: Geometry,
    candidates: np.ndarray,
    covariance: np.ndarray,
    Q: np.ndarray,
    noise: Noise,
    variance_factor: float,
    n: int,
) -> tuple[np.ndarray, float]:
    """The ``n`` candidates that lower ``trace(Q covariance)`` most, greedily (module docstring).

    Args:
        geometry: where the candidates' Jacobians are taken (the nominal: the estimate moves them negligibly).
        candidates: (M, 6) poses (mm, rad).
        covariance: (n_params, n_params) the parameters' covariance at the learned noise (mm^2).
        Q: (n_params, n_params) the criterion weight (:func:`criterion_weight`).
        noise: the declared noise; variance_factor: the learned over the declared, squared.
        n: poses to choose.

    Returns:
        ((n, 6) poses, the criterion ``trace(Q S)`` after them, in units of the target squared).
    """
    A = information_blocks(geometry, candidates, noise) / np.sqrt(variance_factor)
    S = np.array(covariance, float)
    chosen = []
    for _ in range(n):
        k = int(np.argmax(criterion_gains(S, A, Q)))
        chosen.append(k)
        S = add_block(S, A[k])
    return candidates[chosen], float(np.trace(Q @ S))
