"""What the machine adds to every command: scatter beyond the instrument's, mapped to leg space and back.

When the learned pose noise exceeds the declared one by more than its sampling error (the learned variance over
the declared, against ``chi2(r) / r`` of the group's redundancy ``r`` at :data:`factors.thresholds.EXCESS_LEVEL`),
the excess variance is either the instrument's or the machine's. The data cannot tell which. With
``noise.instrument_trusted`` (the declared noise is the instrument's own specification) it is the machine's: an
unmodelled leg error (backlash, screw pitch, stroke nonlinearity act like one over a campaign) with the per-leg
variance ``sigma_r^2 = mean_n tr(J_n C_excess J_n^T) / 6`` (``J_n = dl/dq`` at the measured poses), which every
command carries again: ``J^-1 sigma_r^2 J^-T`` at each workspace pose, as a mean position (mm) and angle (deg)
error, the ``repeatability_mm`` part of the prediction. Without the flag the prediction assumes the excess is the
instrument's and says what the machine would add were it not.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.special import chdtri

from factors.result.document import CalibrationResult
from factors.thresholds import ACCURACY_POSES, EXCESS_LEVEL, MIN_REDUNDANCY
from kinematics.jacobians import dl_dq
from kinematics.simulate import workspace_poses


def excess_variances(result: CalibrationResult) -> tuple[float, float, dict[str, float]] | None:
    """(position mm^2, angle rad^2) excess of the learned over the declared pose noise per component where it is
    significant (0 where not), and the ratios; None when the noise was not learned or nothing is in excess."""
    noise = result.noise
    if noise is None or not noise.learned:
        return None
    out, ratios = [], {}
    for group, declared, estimated in (
        ("position", noise.declared.position_mm, noise.estimated.position_mm),
        ("orientation", np.deg2rad(noise.declared.orientation_deg), np.deg2rad(noise.estimated.orientation_deg)),
    ):
        r = noise.redundancy.get(group, 0.0)
        k2 = (estimated / declared) ** 2
        ratios[group] = float(np.sqrt(k2))
        significant = group not in noise.fixed and significant_excess(k2, r)
        out.append((k2 - 1.0) * declared**2 if significant else 0.0)
    if out[0] == 0.0 and out[1] == 0.0:
        return None
    return out[0], out[1], ratios


def significant_excess(variance_ratio: float, redundancy: float) -> bool:
    """Whether a learned variance over the declared (``s^2``) exceeds 1 by more than its sampling error."""
    return redundancy >= MIN_REDUNDANCY and variance_ratio > float(chdtri(redundancy, EXCESS_LEVEL)) / redundancy


def machine_share(model, nominal, measured_poses: np.ndarray, v_pos: float, v_ori: float) -> tuple[float, ...]:
    """(leg 1-sigma mm, mean position error mm, mean angle error deg) every command carries when the excess pose
    variances ``v_pos`` (mm^2) and ``v_ori`` (rad^2) per component at ``measured_poses`` (N, 6; mm, rad) are a
    leg error of the machine ``model`` (module docstring); over ``nominal``'s workspace."""
    J = dl_dq(model, measured_poses)
    C = np.diag([v_pos] * 3 + [v_ori] * 3)
    leg_var = float(np.mean(np.einsum("nij,jk,nik->n", J, C, J)) / 6.0)
    inverse = np.linalg.inv(dl_dq(model, workspace_poses(nominal, ACCURACY_POSES)))
    P = leg_var * inverse @ np.swapaxes(inverse, 1, 2)
    position = float(np.mean(np.sqrt(np.trace(P[:, :3, :3], axis1=1, axis2=2))))
    orientation = float(np.rad2deg(np.mean(np.sqrt(np.trace(P[:, 3:, 3:], axis1=1, axis2=2)))))
    return float(np.sqrt(leg_var)), position, orientation


def repeatability(result: CalibrationResult) -> dict[str, Any] | None:
    """The machine's share of the scatter as a leg error and the command error it adds over the workspace
    (module docstring): ``{"leg_mm", "position_mm", "orientation_deg", "ratio", "trusted", "statement"}``, or None
    when the learned noise does not exceed the declared."""
    excess = excess_variances(result)
    if excess is None or result.poses is None:
        return None
    v_pos, v_ori, ratios = excess
    leg, position, orientation = machine_share(result.model, result.nominal, result.poses, v_pos, v_ori)
    trusted = bool(result.noise.declared.instrument_trusted)
    scatter = (
        f"the data scatter {ratios['position']:.2f}x (position) and {ratios['orientation']:.2f}x (angles) the "
        "declared noise"
    )
    if trusted:
        statement = (
            f"{scatter}, the instrument's trusted spec: the excess is the machine's, a leg error of "
            f"{leg:.2g} mm (1 sigma) that every command carries: repeatability {position:.2g} mm, "
            f"{orientation:.2g} deg mean, in the prediction"
        )
    else:
        statement = (
            f"{scatter}: the excess was taken as the instrument's; if the declared noise is the instrument's spec "
            f"(declare noise.instrument_trusted), the machine adds {position:.2g} mm, {orientation:.2g} deg to every "
            "command"
        )
    return {
        "leg_mm": leg,
        "position_mm": position,
        "orientation_deg": orientation,
        "ratio": ratios,
        "trusted": trusted,
        "statement": statement,
    }
