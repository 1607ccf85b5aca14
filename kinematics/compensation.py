"""Pose-space compensation tables of a model with condition terms, for controllers that only take those.

A controller that commands with the static model (the geometry at the reference
conditions) reaches the target at other conditions if it asks for
``target + dq(el, T)`` with ``dq = FK_static(l(target; el, T)) - target``, where
``l`` are the commands of the full model (:mod:`kinematics.conditions`). The
table fits ``dq`` at one reference pose as a polynomial per axis in
``e = (el - el_ref) / 90 deg`` (cubic: gravity follows cos and sin) and
``t = T - T_ref`` (linear: expansion is linear in temperature), and states how
well that pose-independent table does elsewhere in the workspace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.conditions import ConditionTerms
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.inverse import leg_lengths

BASIS = ("1", "e", "e^2", "e^3", "t")
AXES = ("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg")


def _basis(conditions: np.ndarray, reference: np.ndarray) -> np.ndarray:
    e = (conditions[:, 0] - reference[0]) / 90.0
    t = conditions[:, 1] - reference[1]
    return np.stack([np.ones_like(e), e, e**2, e**3, t], axis=1)


def pose_corrections(model: Geometry, terms: ConditionTerms, poses: np.ndarray, conditions: np.ndarray) -> np.ndarray:
    """(P, C, 6) corrections ``dq`` (mm, deg) at (P, 6) poses (mm, rad) and (C, 2) conditions (deg, C)."""
    P, C = poses.shape[0], conditions.shape[0]
    q = np.repeat(poses, C, axis=0)
    c = np.tile(conditions, (P, 1))
    commands = terms.commands_from_static(model, leg_lengths(model, q), c, q)
    fk = forward_kinematics(model, commands, initial=q)
    dq = fk.poses - q
    dq[:, 3:] = np.rad2deg(dq[:, 3:])
    dq[~fk.converged] = np.nan
    return dq.reshape(P, C, 6)


@dataclass(frozen=True)
class CompensationTable:
    """Per-axis polynomial corrections (module docstring).

    Attributes:
        reference_pose: (6,) the pose the table is fitted at (mm, rad).
        reference: (2,) reference conditions [deg, C]; coefficients: (6 axes, len(BASIS)) in mm or deg.
        elevation_range_deg, temperature_range_c: (2,) the grid the fit covers.
        fit_max: (6,) largest misfit at the reference pose over the grid (mm, deg).
        workspace_rms, workspace_max: (6,) misfit of the table at workspace poses over the grid.
        n_workspace_poses: how many workspace poses that was measured on.
    """

    reference_pose: np.ndarray
    reference: np.ndarray
    coefficients: np.ndarray
    elevation_range_deg: np.ndarray
    temperature_range_c: np.ndarray
    fit_max: np.ndarray
    workspace_rms: np.ndarray
    workspace_max: np.ndarray
    n_workspace_poses: int


def compensation_table(
    model: Geometry,
    terms: ConditionTerms,
    workspace_poses: np.ndarray,
    reference_pose: np.ndarray | None = None,
    elevation_range_deg: tuple[float, float] = (0.0, 90.0),
    temperature_range_c: tuple[float, float] | None = None,
) -> CompensationTable:
    """Fit the table at ``reference_pose`` (default home) and measure it at ``workspace_poses`` (P, 6; mm, rad).

    ``temperature_range_c`` defaults to the calibrated range widened by 5 K on each side.
    """
    if temperature_range_c is None:
        low, high = terms.data_range[1] if terms.data_range is not None else (terms.reference[1],) * 2
        temperature_range_c = (low - 5.0, high + 5.0)
    el = np.linspace(*elevation_range_deg, 19)
    T = np.linspace(*temperature_range_c, 7)
    grid = np.stack(np.meshgrid(el, T, indexing="ij"), axis=-1).reshape(-1, 2)
    q0 = model.home_pose if reference_pose is None else np.asarray(reference_pose, dtype=float)
    dq0 = pose_corrections(model, terms, q0[None], grid)[0]
    A = _basis(grid, terms.reference)
    coefficients, *_ = np.linalg.lstsq(A, dq0, rcond=None)
    fit_max = np.nanmax(np.abs(A @ coefficients - dq0), axis=0)
    coarse = grid[:: max(1, grid.shape[0] // 40)]
    dq = pose_corrections(model, terms, workspace_poses, coarse)
    miss = dq - (_basis(coarse, terms.reference) @ coefficients)[None]
    return CompensationTable(
        q0,
        terms.reference,
        coefficients.T,
        np.array(elevation_range_deg, dtype=float),
        np.array(temperature_range_c, dtype=float),
        fit_max,
        np.sqrt(np.nanmean(miss**2, axis=(0, 1))),
        np.nanmax(np.abs(miss), axis=(0, 1)),
        int(workspace_poses.shape[0]),
    )
