"""Does a held-out session support the predicted accuracy? (docs/formats.md, ``validation.evidence``).

A held-out pose ``i`` measured with legs ``l_i`` and pose ``q_i`` gives the error
``e_i = FK(model, l_i) - q_i`` (6-vector: mm, and rad per Euler angle). If the
calibration's claim holds, ``e_i`` is the measurement noise (the pose noise, and
the leg noise through ``J_q^{-1}``) plus a model error whose mean size is the
predicted accuracy:

    C_i = S_pose + s_leg^2 J_q^{-1} J_q^{-T} + diag(m_p^2 I_3, m_o^2 I_3),

with ``m`` the per-component sigma whose 3-D mean norm is the prediction
(``mean |N(0, m^2 I_3)| = m sqrt(8 / pi)``). Then ``z_i = e_i^T C_i^{-1} e_i`` is
chi-square with 6 dof and ``sum z_i`` with ``6 n``: the held-out data do not
support the prediction when that sum is significant at ``HELD_OUT_LEVEL``. A pose
whose own ``z_i`` is significant at ``HELD_OUT_LEVEL / n`` (Bonferroni), scaled by
the set's own median ``z`` where that is larger than the claim's, is an outlier of
the held-out set: a spoiled reading to re-measure, or the place where
the model fails. The noise is the one the calibration used (learned by default),
so a noise declared a factor of two off does not decide the verdict; a learned
noise is itself uncertain (redundancy ``r``), so ``sum z_i / (6 n)`` is tested as
F(6 n, r) and each ``z_i / 6`` as F(6, r) (a noise learned 10 % low from ``r`` =
260 made a chi-square test reject clean held-out data; measured: BENCHMARKS.md
"held-out evidence").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from scipy.special import chdtrc, chdtri, fdtrc, fdtri

from factors.result.reader import ReadsBlock
from factors.result.schema import HeldOutEvidencePublic, number
from factors.thresholds import HELD_OUT_LEVEL
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.jacobians import dl_dq
from kinematics.session import Noise

_MEAN_NORM_3D = math.sqrt(8.0 / math.pi)  # mean |x| of x ~ N(0, I_3)
_NORM_VARIANCE_3D = 1.0 - 8.0 / (3.0 * math.pi)  # var |x| / E|x|^2 for an isotropic 3-D Gaussian


@dataclass(frozen=True, kw_only=True)
class HeldOutEvidence(ReadsBlock):
    """The held-out session's verdict on the predicted accuracy.

    Attributes:
        observed_position_mm: mean |FK(model, measured legs) - measured position| over the reached held-out poses, mm.
        expected_position_mm: its expectation if the claim holds (noise and predicted model error), mm.
        expected_spread_mm: the 1-sigma sampling spread of that mean over ``n_poses`` poses, mm.
        statistic, dof, p_value: the chi-square test of all poses (``sum z_i``, ``6 n``).
        supported: False when the test is significant at ``level``; None when there was no prediction.
        outlier_samples: held-out sample indices whose own test is significant at ``level / n``.
        supported_without_outliers: the verdict on the other poses (None when there are no outliers).
        level: the significance level.
        statement: one sentence for a person.
    """

    schema: ClassVar[type] = HeldOutEvidencePublic  # the block's one definition
    where: ClassVar[str] = "validation.evidence"

    observed_position_mm: float
    expected_position_mm: float
    expected_spread_mm: float
    statistic: float
    dof: int
    p_value: float
    supported: bool | None
    outlier_samples: tuple[int, ...]
    supported_without_outliers: bool | None
    level: float
    statement: str

    def to_dict(self) -> dict[str, Any]:
        """JSON form (``outlier_samples`` a list)."""
        return {**self.__dict__, "outlier_samples": list(self.outlier_samples)}

    @classmethod
    def from_block(cls, block: HeldOutEvidencePublic, where: str = "validation.evidence") -> HeldOutEvidence:
        """The evidence of a validated block (null numbers read as NaN)."""
        numbers = ("observed_position_mm", "expected_position_mm", "expected_spread_mm", "statistic", "p_value")
        return cls(
            **{k: number(getattr(block, k)) for k in (*numbers, "level")},
            dof=block.dof,
            supported=block.supported,
            outlier_samples=tuple(block.outlier_samples),
            supported_without_outliers=block.supported_without_outliers,
            statement=block.statement,
        )


def error_covariances(
    model: Geometry, poses: np.ndarray, noise: Noise, predicted_mm: float, predicted_deg: float
) -> np.ndarray:
    """(N, 6, 6) covariance of ``FK(model, l) - q`` per held-out pose if the claim holds (mm, rad).

    Args:
        model: the calibrated model (``J_q`` at the measured poses).
        poses: (N, 6) measured poses (mm, rad).
        noise: the noise the calibration used.
        predicted_mm, predicted_deg: the predicted mean command position (mm) and orientation (deg) error.
    """
    pose_variance = np.r_[np.full(3, noise.position_mm**2), np.full(3, np.deg2rad(noise.orientation_deg) ** 2)]
    model_sigma = np.r_[np.full(3, predicted_mm), np.full(3, np.deg2rad(predicted_deg))] / _MEAN_NORM_3D
    C = np.broadcast_to(np.diag(pose_variance + model_sigma**2), (len(poses), 6, 6)).copy()
    if noise.leg_length_mm > 0:
        J_inv = np.linalg.inv(dl_dq(model, poses))
        C += noise.leg_length_mm**2 * J_inv @ np.swapaxes(J_inv, 1, 2)
    return C


def _pose_differences(fk_poses: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(N, 6) ``fk - q``, Euler angles wrapped to (-pi, pi]."""
    e = fk_poses - poses
    e[:, 3:] = (e[:, 3:] + np.pi) % (2.0 * np.pi) - np.pi
    return e


def held_out_evidence(
    model: Geometry,
    leg_lengths: np.ndarray,
    poses: np.ndarray,
    noise: Noise,
    predicted_mm: float | None,
    predicted_deg: float | None,
    noise_dof: float | None = None,
    level: float = HELD_OUT_LEVEL,
) -> HeldOutEvidence | None:
    """Test a calibration's predicted accuracy on held-out samples (base frame, legs at reference conditions).

    Args:
        model: the calibrated model.
        leg_lengths: (N, 6) measured legs (mm), condition terms already removed.
        poses: (N, 6) measured poses (mm, rad).
        noise: the noise the calibration used.
        predicted_mm, predicted_deg: the accuracy block's prediction (None: nothing to test; the figures still given).
        noise_dof: the redundancy ``noise`` was learned from (None: a known noise).
        level: significance level of the test.

    Returns:
        The evidence, or None when the model reaches none of the poses.
    """
    fk = forward_kinematics(model, leg_lengths, initial=poses)
    reached = np.flatnonzero(fk.converged)
    if reached.size == 0:
        return None
    e = _pose_differences(fk.poses[reached], poses[reached])
    C = error_covariances(model, poses[reached], noise, predicted_mm or 0.0, predicted_deg or 0.0)
    z = np.einsum("ni,ni->n", e, np.linalg.solve(C, e[..., None])[..., 0])
    n = reached.size
    observed = float(np.mean(np.linalg.norm(e[:, :3], axis=1)))
    trace = np.trace(C[:, :3, :3], axis1=1, axis2=2)
    expected = float(np.mean(np.sqrt(trace / 3.0)) * _MEAN_NORM_3D)
    spread = float(math.sqrt(np.sum(trace * _NORM_VARIANCE_3D)) / n)
    statistic, dof = float(np.sum(z)), 6 * n
    p = _p_value(statistic, dof, noise_dof)
    # outliers of the held-out *set*: against its own median scale when that exceeds the claim's (a noise twice the
    # claim's makes every pose large: that is the claim failing, not half of the poses spoiled)
    set_scale = max(1.0, float(np.median(z)) / float(chdtri(6, 0.5)))
    outliers = reached[z > set_scale * _critical(6, noise_dof, level / n)]
    supported = without = None
    if predicted_mm is not None and predicted_deg is not None:
        supported, without = p >= level, _verdict_without(z, np.isin(reached, outliers, invert=True), noise_dof, level)
    return HeldOutEvidence(
        observed_position_mm=observed,
        expected_position_mm=expected,
        expected_spread_mm=spread,
        statistic=statistic,
        dof=dof,
        p_value=p,
        supported=supported,
        outlier_samples=tuple(int(i) for i in outliers),
        supported_without_outliers=without,
        level=level,
        statement=_statement(observed, expected, spread, supported, outliers, without),
    )


def _verdict_without(z: np.ndarray, rest: np.ndarray, noise_dof: float | None, level: float) -> bool | None:
    """The verdict on the poses ``rest`` (bool mask of ``z``) alone; None when all or none are kept."""
    if rest.all() or not rest.any():
        return None
    return _p_value(float(z[rest].sum()), 6 * int(rest.sum()), noise_dof) >= level


def _p_value(statistic: float, dof: int, noise_dof: float | None) -> float:
    """P(sum z > statistic): chi-square(dof) with a known noise, else F(dof, noise_dof) of ``statistic / dof``."""
    if noise_dof is None or not np.isfinite(noise_dof):
        return float(chdtrc(dof, statistic))
    return float(fdtrc(dof, noise_dof, statistic / dof))


def _critical(dof: int, noise_dof: float | None, level: float) -> float:
    """The ``z`` above which one pose's test is significant at ``level``."""
    if noise_dof is None or not np.isfinite(noise_dof):
        return float(chdtri(dof, level))
    return float(dof * fdtri(dof, noise_dof, 1.0 - level))


def _statement(observed, expected, spread, supported, outliers, without) -> str:
    figures = f"held-out mean position error {observed:.3g} mm against {expected:.3g} +- {spread:.2g} mm expected"
    if supported is None:
        return f"{figures} from the noise alone: no predicted accuracy to test"
    verdict = (
        "the held-out data support the predicted accuracy"
        if supported
        else "the held-out data do NOT support the predicted accuracy"
    )
    text = f"{figures} from the prediction and the noise: {verdict}"
    if outliers.size:
        names = ", ".join(str(int(i)) for i in outliers[:10]) + (" ..." if outliers.size > 10 else "")
        rest = {True: "the others support it", False: "the others do not support it either", None: ""}[without]
        text += f"; held-out samples {names} are outliers of the held-out set (re-measure them)"
        text += f"; {rest}" if rest else ""
    return text
