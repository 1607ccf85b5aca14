"""The command table: leg lengths over a grid of elevations and temperatures, from a calibrated actuator and a
collimation model, with the 1-sigma of each leg from both models' covariances (docs/collimation.md).

``legs(e, T) = IK_model(home + q_collimation(e, T), e, T)``: the collimation model gives the pose as an offset
from the actuator's home pose (axes it does not fit stay at home), the calibrated model (with its condition terms,
if any) the commands. Every point is checked against the declared stroke and workspace: a grid that leaves them
is refused, naming the point. First-order propagation: ``var(l_i) = G_i C_theta G_i^T + sum_a (dl_i/dq_a)^2
var(q_a)`` with ``G`` the legs' sensitivity to every calibrated parameter (condition terms included) and
``var(q_a)`` the collimation coefficients' part of axis a's prediction (the scatter of single solutions is not
in a command).
The same legs as a polynomial in (e, T) per leg (:data:`POLYNOMIAL_TERMS`) for control software that evaluates
coefficients, with its fit error over the grid stated.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from factors.collimation.data import AXES
from factors.collimation.model import CollimationModel
from factors.thresholds import ROUNDING
from kinematics.errors import InputError

POLYNOMIAL_TERMS = ("1", "sin_el", "cos_el", "sin_2el", "cos_2el", "T", "T*sin_el", "T*cos_el", "T^2")
FD_STEPS = np.array([1e-4, 1e-4, 1e-4, 1e-7, 1e-7, 1e-7])  # mm, rad: central differences of the commands
MAX_POINTS = 20_000


def grid(spec: str, name: str, unit: str) -> np.ndarray:
    """Grid values from ``"start:stop:step"`` (stop included when it falls on the grid) or ``"a,b,c"``.

    Raises:
        InputError: naming ``name``.
    """
    try:
        if ":" in spec:
            start, stop, step = (float(v) for v in spec.split(":"))
            if not step > 0 or not stop >= start or not np.isfinite(stop - start):
                raise ValueError
            if (stop - start) / step >= MAX_POINTS:
                raise InputError(name, f"{spec!r} has more than {MAX_POINTS:,} values: use a coarser step ({unit})")
            values = np.arange(start, stop + step * ROUNDING, step)  # stop included when on the grid
        else:
            values = np.array([float(v) for v in spec.split(",")])
    except ValueError:
        raise InputError(name, f"expected start:stop:step or a,b,c ({unit}), got {spec!r}") from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise InputError(name, f"expected start:stop:step or a,b,c ({unit}), got {spec!r}")
    return values


@dataclass(frozen=True, kw_only=True)
class CommandTable:
    """Commands over an elevation x temperature grid (row k: elevation index k // n_T, temperature k % n_T).

    Attributes:
        elevation_deg: (M,) and ``temperature_c``: (M,) of each point.
        poses: (M, 6) the collimated pose (mm, deg; absolute: home plus the collimation's offsets).
        leg_lengths: (M, 6) mm; ``sigma_mm``: (M, 6) 1-sigma of each (both covariances).
        polynomial: per leg ``{"terms", "coefficients"}`` (mm per term unit), with ``max_error_mm``/``rms_error_mm``
            over the grid.
        notes: what was assumed (axes at home, the time of a drift term, conditions of a static model).
    """

    elevation_deg: np.ndarray
    temperature_c: np.ndarray
    poses: np.ndarray
    leg_lengths: np.ndarray
    sigma_mm: np.ndarray
    polynomial: dict[str, Any]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def rows(self) -> list[dict[str, float]]:
        """One dict per point: conditions, pose, ``l1..l6``, ``sigma_l1..sigma_l6`` (mm, deg)."""
        out = []
        for k in range(self.leg_lengths.shape[0]):
            row = {"elevation_deg": float(self.elevation_deg[k]), "temperature_c": float(self.temperature_c[k])}
            row.update({axis: float(v) for axis, v in zip(AXES, self.poses[k], strict=True)})
            row.update({f"l{i + 1}": float(self.leg_lengths[k, i]) for i in range(6)})
            row.update({f"sigma_l{i + 1}": float(self.sigma_mm[k, i]) for i in range(6)})
            out.append(row)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The table as JSON (docs/collimation.md)."""
        return {"rows": self.rows(), "polynomial": self.polynomial, "notes": self.notes, "warnings": self.warnings}

    def to_csv(self) -> str:
        """The table as CSV: a header, one line per point."""
        rows = self.rows()
        header = list(rows[0])
        lines = [",".join(header)] + [",".join(f"{row[h]:.6f}" for h in header) for row in rows]
        return "\n".join(lines) + "\n"


def command_table(result, collimation: CollimationModel, elevations, temperatures, time_s=None) -> CommandTable:
    """The command table of a calibrated actuator (:class:`factors.result.document.CalibrationResult`) and a
    collimation model over ``elevations`` (deg) x ``temperatures`` (C), at ``time_s`` (seconds) when the
    collimation model has a drift term (default: the end of its data).

    Raises:
        InputError: a grid point whose pose leaves the declared workspace or whose legs leave the stroke, named by
            its elevation and temperature; a grid of more than :data:`MAX_POINTS` points.
    """
    from kinematics.inverse import leg_lengths_at
    from kinematics.limits import check_command

    E, T = (
        a.ravel() for a in np.meshgrid(np.asarray(elevations, float), np.asarray(temperatures, float), indexing="ij")
    )
    if E.size > MAX_POINTS:
        raise InputError("elevations", f"{E.size} grid points: at most {MAX_POINTS:,}; use coarser steps")
    predicted, warnings = collimation.predict(E, T, time_s)
    poses, notes = _poses(result.model, predicted, E.size)
    conditions = np.column_stack([E, T])
    terms = result.condition_terms
    if terms is None:
        notes.append("the calibrated model has no condition terms: the same legs put it at a pose at any conditions")
    rad = np.c_[poses[:, :3], np.deg2rad(poses[:, 3:])]
    with np.errstate(all="ignore"):
        legs = leg_lengths_at(result.model, rad, terms, conditions)
        # the leg terms at each command (a table has no order: the backlash at the play's middle)
        if (leg_terms := result.leg_correction("none")) is not None:
            legs = leg_terms.commands(legs, result.model.length_scales)
            middle = "; the backlash at the play's middle (a table has no order)" if result.layout.backlash else ""
            notes.append(f"commands include the leg terms ({', '.join(result.layout.leg_terms)}){middle}")
    try:
        check_command(result.model, rad, legs, "grid", overridable=False)
    except InputError as exc:
        raise _named_point(exc, E, T) from None
    variance = _actuator_variance(result, rad, conditions) + _collimation_variance(
        result, collimation, predicted, rad, conditions
    )
    return CommandTable(
        elevation_deg=E,
        temperature_c=T,
        poses=poses,
        leg_lengths=legs,
        sigma_mm=np.sqrt(variance),
        polynomial=polynomial(E, T, legs),
        notes=notes,
        warnings=warnings,
    )


def _poses(model, predicted: dict[str, dict[str, np.ndarray]], m: int) -> tuple[np.ndarray, list[str]]:
    home = np.r_[model.home_pose[:3], np.rad2deg(model.home_pose[3:])]
    poses = np.tile(home, (m, 1))
    for a, axis in enumerate(AXES):
        if axis in predicted:
            poses[:, a] += predicted[axis]["value"]
    at_home = [axis for axis in AXES if axis not in predicted]
    notes = [f"axes {at_home} are not in the collimation model: held at the actuator's home pose"] if at_home else []
    return poses, notes


def _named_point(exc: InputError, E: np.ndarray, T: np.ndarray) -> InputError:
    match = re.fullmatch(r"grid\[(\d+)\]", exc.field)
    if not match:
        return exc
    k = int(match.group(1))
    where = f"grid[elevation_deg={E[k]:g}, temperature_c={T[k]:g}]"
    return InputError(where, exc.message + ": narrow the grid to where the actuator can command")


def _features(result, rad: np.ndarray, conditions: np.ndarray):
    if result.conditions is None:
        return None
    from kinematics.conditions import condition_features

    at = rad if result.layout.pose_dependent else None
    return condition_features(conditions, result.conditions.reference, result.nominal, at)


def _actuator_variance(result, rad: np.ndarray, conditions: np.ndarray) -> np.ndarray:
    """(M, 6) variance of each leg from the calibrated parameters' covariance (condition terms included)."""
    from kinematics.leg_residual import SampleArrays, leg_residual_and_jacobian, stacked_jacobian
    from kinematics.leg_terms import basis_of_targets

    a = SampleArrays.build(result.nominal, np.zeros((rad.shape[0], 6)), rad)
    _, G = leg_residual_and_jacobian(
        a.R, a.offset_vectors, a.length_offsets, a.measured_lengths, result.layout.blocks(result.theta), True,
        a.length_scales, result.layout, _features(result, rad, conditions),
        basis_of_targets(result.layout, result.model, rad),
    )  # fmt: skip
    S = stacked_jacobian(G)  # (M, 6, n): d leg / d parameter
    covariance = np.nan_to_num(result.covariance)
    return np.einsum("mip,pq,miq->mi", S, covariance, S)


def _collimation_variance(result, collimation, predicted, rad: np.ndarray, conditions: np.ndarray) -> np.ndarray:
    """(M, 6) variance of each leg from the collimation coefficients, through d legs / d pose (central
    differences of the actuator's own commands)."""
    from kinematics.inverse import leg_lengths_at

    terms = result.condition_terms
    variance = np.zeros((rad.shape[0], 6))
    for a, axis in enumerate(AXES):
        if axis not in predicted:
            continue
        step = np.zeros(6)
        step[a] = FD_STEPS[a]
        with np.errstate(all="ignore"):
            up = leg_lengths_at(result.model, rad + step, terms, conditions)
            down = leg_lengths_at(result.model, rad - step, terms, conditions)
        per_unit = (up - down) / (2 * FD_STEPS[a]) * (np.pi / 180 if a >= 3 else 1.0)  # mm per mm, per deg
        variance += per_unit**2 * predicted[axis]["sigma_mean"][:, None] ** 2
    return variance


def polynomial_basis(elevation_deg: np.ndarray, temperature_c: np.ndarray, terms=POLYNOMIAL_TERMS) -> np.ndarray:
    """(M, len(terms)) basis of the legs' polynomial form at elevations (deg) and temperatures (C)."""
    el = np.deg2rad(np.asarray(elevation_deg, dtype=float))
    T = np.asarray(temperature_c, dtype=float)
    columns = {
        "1": np.ones_like(el), "sin_el": np.sin(el), "cos_el": np.cos(el), "sin_2el": np.sin(2 * el),
        "cos_2el": np.cos(2 * el), "T": T, "T*sin_el": T * np.sin(el), "T*cos_el": T * np.cos(el), "T^2": T**2,
    }  # fmt: skip
    return np.column_stack([columns[t] for t in terms])


def polynomial(E: np.ndarray, T: np.ndarray, legs: np.ndarray) -> dict[str, Any]:
    """Per leg, least-squares coefficients of :data:`POLYNOMIAL_TERMS` over the grid (temperature terms dropped when
    the grid has too few temperatures to fix them), and the fit's largest and RMS error over the grid (mm)."""
    n_temperatures, n_elevations = np.unique(T).size, np.unique(E).size
    terms = [t for t in POLYNOMIAL_TERMS if ("T" not in t or n_temperatures >= (3 if t == "T^2" else 2))]
    terms = [t for t in terms if not t.endswith("2el") or n_elevations >= 5]
    X = polynomial_basis(E, T, terms)
    out: dict[str, Any] = {"terms": terms}
    for i in range(6):
        beta = np.linalg.lstsq(X, legs[:, i], rcond=None)[0]
        error = legs[:, i] - X @ beta
        out[f"l{i + 1}"] = {
            "coefficients": dict(zip(terms, beta.tolist(), strict=True)),
            "max_error_mm": float(np.abs(error).max()),
            "rms_error_mm": float(np.sqrt(np.mean(error**2))),
        }
    return out
