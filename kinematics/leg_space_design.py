"""Designs that can see the actuators' own errors: the order a design is measured in, and each leg-space term's
predicted sigma (docs/campaign.md, "Design the poses").

A leg-space effect (:mod:`factors.accuracy.leg_space_tests`) adds ``b_i x_i(n)`` mm to leg i's length at sample
n, ``x`` a function of the commands in the order they are sent:

* ``backlash``: the sign of each leg's commanded change since the previous sample (0 for the first);
* ``pitch``: ``sin`` and ``cos`` of ``2 pi l / lead`` (two coefficients per leg, mm);
* ``stroke``: ``u`` and ``u^2``, ``u`` the leg's length over its stroke mapped to -1..1 (the declared stroke, or
  the commands' range): two coefficients per leg, mm;
* ``scale``: ``l`` (a dimensionless coefficient).

The first three are the model's own columns (:func:`kinematics.leg_terms.leg_basis`, the model without the
scale errors), so that a design's sigma is the one a calibration with the term would have.

Were ``b`` estimated with the 42 parameters, its covariance would be the inverse of the augmented information
``sum [A_n T_n]^T [A_n T_n] + P``: ``A_n`` the whitened parameter Jacobian (6, 42) of sample n, ``T_n = W_n
diag(x(n))`` its whitened term columns, ``P`` the priors (the parameters' and ``TERM_PRIOR_MM`` on each
coefficient). A pose reached from one side only leaves backlash nearly confounded with the leg-length offsets;
:func:`both_sides` measures every designed pose twice, once approached from below and once from above: the
platform is moved ``offset_mm`` down (every leg shorter, the legs rising from base to platform) and up around
it, ``[q - d, q, q + d, q]``, all four measured.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from kinematics.backlash import approach_signs
from kinematics.geometry import N_PARAMS, Geometry, Workspace
from kinematics.inverse import leg_lengths
from kinematics.jacobians import dl_dq, dl_dtheta
from kinematics.leg_noise import whitening_matrices
from kinematics.leg_terms import leg_basis, stroke_range
from kinematics.limits import leg_limits
from kinematics.parameters import ParameterLayout
from kinematics.session import Noise

LEG_TERMS = ("backlash", "pitch", "stroke", "scale")
TERM_UNITS = {"backlash": "mm", "pitch": "mm", "stroke": "mm", "scale": "1"}
TERM_PRIOR_MM = 10.0  # the coefficients' weak prior, as the parameters' (mm; the scale's: 1)
DEFAULT_LEAD_MM = 5.0
APPROACH_OFFSET_MM = 1.0  # the pre-move that takes up a play: far above any backlash, far inside any workspace


def term_columns(geometry: Geometry, commands: np.ndarray, lead_mm: float = DEFAULT_LEAD_MM) -> dict[str, np.ndarray]:
    """{term: (N, 6, k) leg-space columns ``x`` (module docstring)} of ``commands`` (N, 6) mm sent in order."""
    c = np.asarray(commands, dtype=float)
    layout = ParameterLayout.for_terms(False, ("pitch", "stroke"), lead_mm, stroke_range(geometry.stroke_mm, c))
    pitch_and_stroke = leg_basis(layout, c)  # (N, 6, 4): sin, cos, u, u^2
    return {
        "backlash": approach_signs(c)[:, :, None],
        "pitch": pitch_and_stroke[:, :, :2],
        "stroke": pitch_and_stroke[:, :, 2:],
        "scale": c[:, :, None],
    }


def leg_term_sigmas(
    geometry: Geometry,
    poses: np.ndarray,
    noise: Noise,
    prior_sigma_mm: float = 10.0,
    lead_mm: float = DEFAULT_LEAD_MM,
) -> dict[str, float]:
    """{term: RMS over the legs of the predicted 1-sigma of its coefficients (:data:`TERM_UNITS`)} were each
    term of :data:`LEG_TERMS` estimated, alone, with the 42 parameters from ``poses`` (N, 6; mm, rad) measured
    in this order with ``noise`` (module docstring)."""
    W = whitening_matrices(geometry, poses, noise)  # (N, 6, 6)
    A = W @ dl_dtheta(geometry, poses)
    out = {}
    for term, x in term_columns(geometry, leg_lengths(geometry, poses), lead_mm).items():
        B = np.concatenate([A, _whitened(W, x)], axis=2)
        F = np.einsum("nki,nkj->ij", B, B)
        F[np.diag_indices(N_PARAMS)] += 1.0 / prior_sigma_mm**2
        F[np.arange(N_PARAMS, F.shape[0]), np.arange(N_PARAMS, F.shape[0])] += 1.0 / TERM_PRIOR_MM**2
        variances = np.diag(np.linalg.inv(F))[N_PARAMS:]
        out[term] = float(np.sqrt(variances.mean()))
    return out


ORDER_FREE_TERMS = ("pitch", "stroke", "scale")  # functions of a pose's own legs: a design can choose for them


def term_blocks(geometry: Geometry, poses: np.ndarray, noise: Noise, terms) -> np.ndarray:
    """(N, 6, k) the whitened columns ``W_n diag(x(n))`` of the order-free leg-space ``terms`` (a subset of
    :data:`ORDER_FREE_TERMS`) at ``poses`` (N, 6; mm, rad), leg-major per term: what a design for the parameters
    and these terms adds to each pose's information block."""
    W = whitening_matrices(geometry, poses, noise)
    columns = term_columns(geometry, leg_lengths(geometry, poses))
    return np.concatenate([_whitened(W, columns[term]) for term in terms], axis=2)


def _whitened(W: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(N, 6, 6 k) whitened term columns ``W_n diag(x(n))`` of columns ``x`` (N, 6, k): leg i's k columns
    ``W[:, :, i] x[:, i, j]``, leg-major like the parameters."""
    return (W[:, :, :, None] * x[:, None, :, :]).reshape(x.shape[0], 6, -1)


def both_sides(geometry: Geometry, poses: np.ndarray, offset_mm: float = APPROACH_OFFSET_MM) -> np.ndarray:
    """(4 N, 6) the measuring sequence that reaches each of ``poses`` (N, 6; mm, rad) from below and from above:
    ``[q - d, q, q + d, q]`` per pose, ``d`` ``offset_mm`` along the platform's z (module docstring).

    Raises:
        ValueError: when moving the platform up does not lengthen every leg at some pose (legs that do not rise
            from the base to the platform: no single move approaches all legs from one side).
    """
    poses = np.asarray(poses, dtype=float)
    rising = dl_dq(geometry, poses)[:, :, 2]  # (N, 6) d l_i / d z
    if np.any(rising <= 0):
        n = int(np.flatnonzero((rising <= 0).any(axis=1))[0])
        raise ValueError(f"poses[{n}]: moving the platform up does not lengthen every leg; approach from both sides")
    d = np.zeros(6)
    d[2] = offset_mm
    return np.stack([poses - d, poses, poses + d, poses], axis=1).reshape(-1, 6)


def with_room(workspace: Workspace, offset_mm: float = APPROACH_OFFSET_MM) -> Workspace:
    """``workspace`` with its z half range less ``offset_mm``: room for :func:`both_sides`' moves about a pose.

    Raises:
        ValueError: when the z half range is no larger than the offset.
    """
    x, y, z = workspace.half_range_mm
    if z <= offset_mm:
        raise ValueError(f"approach: the workspace's z half range {z:g} mm leaves no room for {offset_mm:g} mm moves")
    return replace(workspace, half_range_mm=(x, y, z - offset_mm))


def stroke_with_room(
    geometry: Geometry, stroke_mm: tuple[float, float] | None, offset_mm: float = APPROACH_OFFSET_MM
) -> tuple[float, float] | None:
    """(min, max) mm: the stroke a both-sides design's poses keep to, the declared stroke (and ``stroke_mm``)
    less ``offset_mm`` at each end (a move of ``offset_mm`` in z changes no leg by more); None when neither is
    declared."""
    if stroke_mm is None and geometry.stroke_mm is None:
        return None
    low, high = leg_limits(geometry, stroke_mm)
    return float(np.max(low)) + offset_mm, float(np.min(high)) - offset_mm
