"""The command space drift is tested in (:mod:`factors.drift.compare`): leg commands over the workspace.

``J`` (6M, n) is the Jacobian of the leg lengths (mm) model A commands at M seeded
workspace poses (and, with condition terms, at conditions drawn over A's
calibrated range) with respect to the parameters. The covariance ``J S J^T`` of
the command difference has rank at most n, so everything is done in n
coordinates: ``J = Q R`` and ``z = R d``. Whitened by the eigen-decomposition
of ``R S R^T`` (directions below ``RELATIVE_RANK_TOL`` of the largest dropped),
``w = T d`` is N(0, I) under "no change". The frame gauge (when conventions
differ) is the span of ``T G``, ``G`` (n, 12) the rigid motions of the base
joints and of the platform joints; it is projected out of ``w`` and of every
tested direction.

Magnitudes (the commanded-pose change, the noise-only change, each
calibration's predicted command error) are taken after removing, by plain
least squares in leg-command space, whatever a re-framing explains
(``span(J G)``) when the conventions differ. A tracker-frame calibration fixes
its frames by the nominal joints' centroid, which its data hardly see: measured
on the paper protocol, its predicted command error is 1.3 mm in its own frames
but 0.007 mm once a re-framing is allowed (0.009 mm for a base-frame campaign),
and only the latter says anything about the machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from factors.result.document import CalibrationResult
from factors.thresholds import RELATIVE_RANK_TOL
from kinematics.conditions import condition_features
from kinematics.jacobians import dl_dq
from kinematics.leg_noise import invert_jacobians
from kinematics.leg_residual import SampleArrays, leg_residual_and_jacobian, stacked_jacobian
from kinematics.leg_terms import basis_of_targets
from kinematics.parameters import N_LEGS, ParameterLayout
from kinematics.simulate import workspace_poses
from kinematics.transforms import skew


@dataclass(frozen=True, kw_only=True)
class CommandTest:
    """The joint test's pieces.

    Attributes:
        w: (k,) whitened command difference, gauge removed.
        chi2: ``|w|^2``; dof: its degrees of freedom.
        d: (n,) the parameter difference (mm).
        T: (k, n) the whitening of the difference's covariance (``w = T d`` before the gauge is removed).
        basis: (k, r) orthonormal basis of the whitened gauge directions, or None without a gauge.
    """

    w: np.ndarray
    chi2: float
    dof: int
    d: np.ndarray
    T: np.ndarray
    basis: np.ndarray | None

    def project(self, X: np.ndarray) -> np.ndarray:
        """``X`` (k, ...) without its component in the whitened gauge span."""
        return _without(self.basis, X)


def _without(basis: np.ndarray | None, X: np.ndarray) -> np.ndarray:
    """``X`` (k, ...) less its component in the span of the orthonormal ``basis`` (k, r), if any."""
    return X if basis is None else X - basis @ (basis.T @ X)


def gauge_directions(result: CalibrationResult) -> np.ndarray:
    """(n, 12) parameter changes of a rigid re-framing: base translation, base rotation (mm/rad), the same for the
    platform, at the joints of ``result``'s model (columns of unit translation and unit rotation)."""
    layout = result.layout
    k = layout.per_leg
    G = np.zeros((layout.n_params, 12))
    base, platform = result.model.base_joints, result.model.platform_joints
    for i in range(N_LEGS):
        o = k * i
        G[o + 4 : o + 7, 0:3] = np.eye(3)
        G[o + 4 : o + 7, 3:6] = -skew(base[i])  # omega x b = -[b]x omega
        G[o : o + 3, 6:9] = np.eye(3)
        G[o : o + 3, 9:12] = -skew(platform[i])
    return G


def command_jacobian(result: CalibrationResult, poses: np.ndarray, features: np.ndarray | None) -> np.ndarray:
    """(6M, n) d(commanded leg lengths, mm)/d(parameters) of ``result``'s model at poses (M, 6; mm, rad) (the
    backlash term's approach: the poses commanded in order)."""
    layout: ParameterLayout = result.layout
    arrays = SampleArrays.build(result.nominal, np.zeros((len(poses), N_LEGS)), poses)
    _, G = leg_residual_and_jacobian(
        arrays.R,
        arrays.offset_vectors,
        arrays.length_offsets,
        arrays.measured_lengths,
        layout.blocks(result.theta),
        True,
        arrays.length_scales,
        layout,
        features,
        basis_of_targets(layout, result.model, poses),
    )
    return -stacked_jacobian(G).reshape(-1, layout.n_params)  # the residual is measured - commanded


class CommandSpace:
    """Commands of two calibrations over a workspace, whitened (module docstring)."""

    def __init__(self, J: np.ndarray, poses_inverse: np.ndarray, G: np.ndarray | None):
        self.J = J
        self.poses_inverse = poses_inverse  # (M, 6, 6) d pose / d legs at each pose
        self.G = G
        self.R = np.linalg.qr(J, mode="r")
        # orthonormal basis of the command changes a re-framing explains (none in a shared convention)
        self.reframing = None if G is None else np.linalg.qr(J @ G)[0]

    @classmethod
    def of(cls, result_a: CalibrationResult, result_b: CalibrationResult, n_poses: int, gauge: bool, seed: int = 0):
        """The space of ``result_a``'s commands at ``n_poses`` workspace poses of ``seed`` (and conditions)."""
        poses = workspace_poses(result_a.nominal, n_poses, seed)
        features = None
        if result_a.layout.terms:
            low, high = result_a.conditions.data_range[:, 0], result_a.conditions.data_range[:, 1]
            conditions = np.random.default_rng(1).uniform(low, high, (n_poses, 2))
            at = poses if result_a.layout.pose_dependent else None
            features = condition_features(conditions, result_a.conditions.reference, result_a.nominal, at)
        J = command_jacobian(result_a, poses, features)
        inverse = invert_jacobians(dl_dq(result_a.model, poses), "workspace poses")
        return cls(J, inverse, gauge_directions(result_a) if gauge else None)

    def _whitening(self, S: np.ndarray) -> np.ndarray:
        """(k, n) ``T`` with ``T d`` N(0, I) for d ~ N(0, S), over the well-determined directions."""
        Sz = self.R @ S @ self.R.T
        evals, evecs = np.linalg.eigh(0.5 * (Sz + Sz.T))
        keep = evals > evals.max() * RELATIVE_RANK_TOL
        return (evecs[:, keep] / np.sqrt(evals[keep])).T @ self.R

    def _gauge_basis(self, T: np.ndarray) -> np.ndarray | None:
        """(k, r) orthonormal basis of the whitened gauge directions, or None without a gauge."""
        if self.G is None:
            return None
        U, s, _ = np.linalg.svd(T @ self.G, full_matrices=False)
        return U[:, s > s.max() * RELATIVE_RANK_TOL]

    def test(self, d: np.ndarray, S: np.ndarray) -> CommandTest:
        """The joint test of a parameter difference ``d`` (n,) with covariance ``S`` (n, n)."""
        T = self._whitening(S)
        basis = self._gauge_basis(T)
        w = _without(basis, T @ d)
        dof = w.size - (0 if basis is None else basis.shape[1])
        return CommandTest(w=w, chi2=float(w @ w), dof=int(dof), d=d, T=T, basis=basis)

    def leg_attribution(self, test: CommandTest, layout: ParameterLayout, names) -> tuple[dict, ...]:
        """Per leg: how well a change of its length offset (and scale) alone explains the test (likelihood ratio)."""
        from scipy.special import chdtrc

        out = []
        for i in range(N_LEGS):
            columns = [layout.per_leg * i + layout.column("dl")]
            if layout.scale_factors:
                columns.append(layout.per_leg * i + layout.column("ds"))
            B = test.project(test.T[:, columns])
            beta, *_ = np.linalg.lstsq(B, test.w, rcond=None)
            lr = float(np.sum((B @ beta) ** 2))
            rest = max(test.chi2 - lr, 0.0)
            std = np.sqrt(np.diag(np.linalg.pinv(B.T @ B)))
            out.append(
                {
                    "leg": i + 1,
                    "change": {names[c]: float(b) for c, b in zip(columns, beta, strict=True)},
                    "std": {names[c]: float(s) for c, s in zip(columns, std, strict=True)},
                    "likelihood_ratio": lr,
                    "p_value": float(chdtrc(len(columns), lr)),
                    "p_rest": float(chdtrc(max(test.dof - len(columns), 1), rest)),
                }
            )
        return tuple(out)

    def pose_changes(self, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commanded-pose changes of parameter changes ``D`` (..., n), less what a re-framing explains when the
        conventions differ: (position mm, angle deg), each (..., M)."""
        dq = (D @ self._pose_sensitivity.T).reshape(*D.shape[:-1], -1, N_LEGS)
        squares = dq * dq
        return np.sqrt(squares[..., :3].sum(axis=-1)), np.rad2deg(np.sqrt(squares[..., 3:].sum(axis=-1)))

    @property
    def pose_sensitivity(self) -> np.ndarray:
        """(6M, n) d(commanded pose at each workspace pose, mm and rad)/d(parameters), re-framings removed."""
        return self._pose_sensitivity

    @cached_property
    def _pose_sensitivity(self) -> np.ndarray:
        """(6M, n) d(commanded pose at each of the M poses, mm and rad)/d(parameters), less what a re-framing
        explains when the conventions differ (computed once: a matrix product per call instead of M solves)."""
        J = self.J if self.reframing is None else self.J - self.reframing @ (self.reframing.T @ self.J)
        m, n = self.poses_inverse.shape[0], J.shape[1]
        return np.einsum("mij,mjn->min", self.poses_inverse, J.reshape(m, N_LEGS, n)).reshape(m * N_LEGS, n)

    def _draws(self, S: np.ndarray, n: int, seed: int) -> np.ndarray:
        evals, evecs = np.linalg.eigh(0.5 * (S + S.T))
        root = evecs * np.sqrt(np.clip(evals, 0.0, None))
        return np.random.default_rng(seed).standard_normal((n, S.shape[0])) @ root.T

    def command_change(self, test: CommandTest, S: np.ndarray, n_draws: int) -> dict:
        """Mean and max commanded-pose change over the poses, beside the mean that noise alone gives."""
        pos, ang = self.pose_changes(test.d)
        noise_pos, noise_ang = self.pose_changes(self._draws(S, n_draws, 1))
        return {
            "position_mm": {"mean": float(pos.mean()), "max": float(pos.max()), "noise_mean": float(noise_pos.mean())},
            "orientation_deg": {
                "mean": float(ang.mean()),
                "max": float(ang.max()),
                "noise_mean": float(noise_ang.mean()),
            },
            "poses": int(self.poses_inverse.shape[0]),
        }

    def predicted_errors(self, covariance: np.ndarray, n_draws: int = 500) -> tuple[np.ndarray, np.ndarray]:
        """(position mm, angle deg), each (n_draws, M): command errors of seeded draws from a calibration's
        covariance at the poses (less what a re-framing explains when the conventions differ)."""
        return self.pose_changes(self._draws(covariance, n_draws, 2))

    def predicted_error(self, covariance: np.ndarray, n_draws: int = 500) -> tuple[float, float]:
        """(mean position mm, mean angle deg) of :meth:`predicted_errors`."""
        pos, ang = self.predicted_errors(covariance, n_draws)
        return float(pos.mean()), float(ang.mean())

    def threshold(
        self, result_a, result_b, threshold_mm: float | None, threshold_deg: float | None, widen=(1.0, 1.0)
    ) -> dict:
        """The practical thresholds: given, or the larger of the two calibrations' predicted command errors over
        these poses, each covariance widened by ``widen`` (the accuracy block's predicted over covariance figure)."""
        predicted = [
            self.predicted_error(k**2 * r.covariance) for r, k in zip((result_a, result_b), widen, strict=True)
        ]
        default_mm, default_deg = max(p[0] for p in predicted), max(p[1] for p in predicted)
        given = threshold_mm is not None or threshold_deg is not None
        if given:
            basis = "given"
        elif max(widen) > 1.0:
            factors = ", ".join(f"{w:.2f}x" for w in widen)
            basis = (
                "the larger predicted command error of the two calibrations: their accuracy blocks' figure (the "
                f"covariance widened {factors} by the model error their checks revealed)"
            )
        else:
            basis = (
                "the larger predicted command error of the two calibrations (their accuracy blocks' figure: the "
                "covariance's, no model error revealed)"
            )
        return {
            "position_mm": default_mm if threshold_mm is None else float(threshold_mm),
            "orientation_deg": default_deg if threshold_deg is None else float(threshold_deg),
            "basis": basis,
            "predicted_a": {"position_mm": predicted[0][0], "orientation_deg": predicted[0][1]},
            "predicted_b": {"position_mm": predicted[1][0], "orientation_deg": predicted[1][1]},
        }
