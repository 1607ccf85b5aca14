"""Noise scales learned from the data: a robust start, then variance-component estimation.

Users rarely know their instrument's noise to a factor of two, and position and
orientation are often wrong by different factors. With ``estimate_noise`` (the
default) the robust stage rescales the declared 1-sigma values per group:
``position`` (the three position components of the measured pose),
``orientation`` (the three angles) and, when declared, ``leg_length``.

1. Start: the median absolute whitened residual at the Huber solution, per
   group (1.4826 MAD is sigma for Gaussian data; impulses barely move it).
2. Variance components (Foerstner's estimator) on the components the Tukey
   stage keeps: with ``e`` the whitened residuals (rejected ones zeroed),
   ``C_g`` group g's share of their covariance (``W J_q D_g J_q^T W^T``; for the
   leg group ``s_leg^2 W W^T``) and ``R = I - A N^-1 A^T`` the redundancy of the
   kept components, ``s_g^2 <- s_g^2 (e^T C_g e) / tr(R C_g)``. Iterated with the
   kept set decided again, until the scales move by less than 0.1 %.

A group with too little redundancy (``tr(R C_g)`` below ``MIN_REDUNDANCY``) keeps
its declared sigma, and the result says so. The estimate is what the robust
thresholds and the covariance then use; ``declared`` and ``estimated`` are both
reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from factors.problem.core import CalibrationProblem, State
from factors.result.reader import ReadsBlock
from factors.result.schema import NoisePublic
from factors.thresholds import (
    MAD_TO_SIGMA,
    MIN_REDUNDANCY,
    NOISE_DIFFERENCE_WARNING,
    NOISE_RATIO_RANGE,
    NOISE_SETTLED,
    ROUNDING,
)
from kinematics.errors import InputError
from kinematics.parameters import N_LEGS
from kinematics.session import Noise

GROUPS = ("position", "orientation", "leg_length")
CHUNK = 1024


@dataclass(frozen=True, kw_only=True)
class NoiseEstimate(ReadsBlock):
    """Declared and estimated noise.

    Attributes:
        declared: the session's noise.
        estimated: the noise the calibration used (equal to ``declared`` when not learned).
        learned: whether the noise was estimated from the data.
        redundancy: per group, the redundancy ``tr(R C_g)`` of the kept components.
        fixed: groups kept at their declared value (too little redundancy, or not declared).
        iterations: variance-component iterations.
    """

    schema: ClassVar[type] = NoisePublic  # the block's one definition
    where: ClassVar[str] = "noise"

    declared: Noise
    estimated: Noise
    learned: bool
    redundancy: dict[str, float] = field(default_factory=dict)
    fixed: tuple[str, ...] = ()
    iterations: int = 0

    def ratios(self) -> dict[str, float]:
        """Estimated over declared 1-sigma per group (declared groups only)."""
        out = {}
        for group, (a, b) in _pairs(self.declared, self.estimated).items():
            if a > 0:
                out[group] = b / a
        return out

    def warnings(self) -> list[str]:
        """Sentences for groups whose estimate differs from the declared value by more than 30 %, whose estimate
        is held at the limit of ``NOISE_RATIO_RANGE``, or whose sigma could not be learned (used unchecked)."""
        out = []
        units = {"position": "mm", "orientation": "deg", "leg_length": "mm"}
        pairs = _pairs(self.declared, self.estimated)
        for group, ratio in self.ratios().items():
            a, b = pairs[group]
            unit = units[group]
            if self.learned and group in self.fixed:
                out.append(
                    f"the {group} noise could not be learned from these data (redundancy "
                    f"{self.redundancy.get(group, 0.0):.3g} < {MIN_REDUNDANCY:g}): the declared {a:.3g} {unit} is "
                    "used unchecked"
                )
            elif self.learned and ratio <= NOISE_RATIO_RANGE[0] * (1 + ROUNDING):
                out.append(
                    f"the data scatter less than {NOISE_RATIO_RANGE[0]:g} times the declared {group} noise "
                    f"{a:.3g} {unit}: the learned sigma is held at that limit ({b:.3g} {unit}), so the covariance "
                    "is pessimistic; declare the instrument's real noise"
                )
            elif abs(ratio - 1.0) > NOISE_DIFFERENCE_WARNING and group not in self.fixed:
                out.append(
                    f"declared {group} noise {a:.3g} {unit} (1 sigma), the data say {b:.3g} "
                    f"{unit} ({ratio:.2f}x): the estimate is used for outlier rejection and the covariance"
                )
        return out

    def to_dict(self) -> dict[str, Any]:
        """The ``noise`` block of a Result (mm, deg)."""
        return {
            "learned": self.learned,
            "declared": self.declared.to_dict(),
            "estimated": self.estimated.to_dict(),
            "ratio": self.ratios(),
            "redundancy": self.redundancy,
            "fixed": list(self.fixed),
            "iterations": self.iterations,
        }

    @classmethod
    def from_block(cls, block: NoisePublic, where: str) -> NoiseEstimate:
        """The block of a validated ``noise`` block (:class:`NoisePublic`)."""
        return cls(
            declared=Noise.from_dict(block.declared),
            estimated=Noise.estimate(**block.estimated),
            learned=block.learned,
            redundancy=dict(block.redundancy),
            fixed=tuple(block.fixed),
            iterations=block.iterations,
        )


def _pairs(a: Noise, b: Noise) -> dict[str, tuple[float, float]]:
    return {
        "position": (a.position_mm, b.position_mm),
        "orientation": (a.orientation_deg, b.orientation_deg),
        "leg_length": (a.leg_length_mm, b.leg_length_mm),
    }


def _scaled(noise: Noise, factors: dict[str, float], declared: Noise | None = None) -> Noise:
    """``noise`` times per-group factors, the result held within NOISE_RATIO_RANGE of ``declared``."""
    if declared is not None:
        current = _pairs(declared, noise)
        for g, f in list(factors.items()):
            a, b = current[g]
            if a > 0 and b > 0:
                factors[g] = float(np.clip(f * b / a, *NOISE_RATIO_RANGE)) * a / b
    return Noise.estimate(
        noise.position_mm * factors.get("position", 1.0),
        noise.orientation_deg * factors.get("orientation", 1.0),
        noise.leg_length_mm * factors.get("leg_length", 1.0),
    )


def active_groups(noise: Noise) -> tuple[str, ...]:
    """Groups whose sigma is declared (the leg group only with a non-zero leg sigma)."""
    return GROUPS if noise.leg_length_mm > 0 else GROUPS[:2]


def mad_start(problem: CalibrationProblem, state: State, declared: Noise) -> Noise:
    """Noise rescaled by 1.4826 MAD of the whitened residuals at ``state`` (per pose group without leg noise)."""
    e = np.abs(problem.whitened(state))
    noise = problem.noise
    if noise.leg_length_mm > 0:  # whitened components mix the groups: one common factor
        s = MAD_TO_SIGMA * float(np.median(e))
        factors = dict.fromkeys(GROUPS, s)
    else:
        factors = {
            "position": MAD_TO_SIGMA * float(np.median(e[:, :3])),
            "orientation": MAD_TO_SIGMA * float(np.median(e[:, 3:])),
        }
    factors = {g: f if np.isfinite(f) and f > 0 else 1.0 for g, f in factors.items()}
    return _scaled(noise, factors, declared)


def _group_covariances(problem: CalibrationProblem, groups: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Per group, (N, 6, 6) share of the whitened residuals' covariance at the current noise."""
    J, W, noise = problem.measurement_J, problem.W, problem.noise
    sigma = noise.pose_sigmas
    out = {}
    for group in groups:
        if group == "leg_length":
            C = noise.leg_length_mm**2 * (W @ np.swapaxes(W, 1, 2))
        else:
            d = np.zeros(6)
            sel = slice(0, 3) if group == "position" else slice(3, 6)
            d[sel] = sigma[sel] ** 2
            WJ = W @ J
            C = np.einsum("nik,k,njk->nij", WJ, d, WJ)
        out[group] = C
    return out


def _hat_blocks(ev, M: np.ndarray, N_inv: np.ndarray) -> np.ndarray:
    """(N, 6, 6) blocks ``A_n N^-1 A_n^T`` of the hat matrix of the weighted whitened Jacobian."""
    G, P = ev.G, ev.P
    n, _, k = G.shape
    m = N_LEGS * k
    out = np.empty((n, 6, 6))
    for start in range(0, n, CHUNK):
        rows = slice(start, start + CHUNK)
        Gc = G[rows]
        # D[n, i, j] = G[n, i] N^-1[i, j] G[n, j]: one matrix product per leg i, then a product with G
        Y = np.stack([Gc[:, i, :] @ N_inv[k * i : k * (i + 1), :m] for i in range(N_LEGS)], axis=1)
        D = np.einsum("nijb,njb->nij", Y.reshape(len(Gc), N_LEGS, N_LEGS, k), Gc)
        if P is not None:
            Pc = P[rows]
            X = np.stack([Gc[:, i, :] @ N_inv[k * i : k * (i + 1), m:] for i in range(N_LEGS)], axis=1)
            cross = X @ np.swapaxes(Pc, 1, 2)
            D += cross + np.swapaxes(cross, 1, 2) + Pc @ N_inv[m:, m:] @ np.swapaxes(Pc, 1, 2)
        out[rows] = M[rows] @ D @ np.swapaxes(M[rows], 1, 2)
    return out


def variance_components(
    problem: CalibrationProblem, state: State, weights: np.ndarray
) -> tuple[dict[str, float], dict[str, float]]:
    """One Foerstner step on the kept components: (factor on each group's sigma, redundancy per group)."""
    groups = active_groups(problem.noise)
    kept = (weights > 0).astype(float)
    H, _, ev = problem.information(state, kept)
    try:
        N_inv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        raise InputError(
            "samples", "the kept samples and the priors do not determine the parameters: the noise cannot be learned"
        ) from None
    M = kept[:, :, None] * problem.W
    hat = _hat_blocks(ev, M, N_inv)
    e = problem.whiten(ev.r) * kept
    factors, redundancy = {}, {}
    if problem.noise.leg_length_mm == 0:
        # the whitened residual is the pose error over its sigmas: each group owns three components
        h = np.einsum("nii->ni", hat)
        for group, sel in (("position", slice(0, 3)), ("orientation", slice(3, 6))):
            numerator = float(np.sum(e[:, sel] ** 2))
            r = float(np.sum(kept[:, sel]) - np.sum(h[:, sel]))
            redundancy[group] = r
            factors[group] = np.sqrt(numerator / r) if r >= MIN_REDUNDANCY and numerator > 0 else 1.0
        return factors, redundancy
    for group, C in _group_covariances(problem, groups).items():
        C = C * kept[:, :, None] * kept[:, None, :]
        numerator = float(np.einsum("ni,nij,nj->", e, C, e))
        r = float(np.einsum("nii->", C) - np.einsum("nij,nji->", hat, C))
        redundancy[group] = r
        factors[group] = np.sqrt(numerator / r) if r >= MIN_REDUNDANCY and numerator > 0 else 1.0
    return factors, redundancy


def update(
    problem: CalibrationProblem, state: State, weights: np.ndarray, declared: Noise
) -> tuple[bool, dict[str, float]]:
    """Rescale the problem's noise by one variance-component step; returns (settled, redundancy)."""
    factors, redundancy = variance_components(problem, state, weights)
    new = _scaled(problem.noise, factors, declared)
    moved = [b / a - 1.0 for a, b in _pairs(problem.noise, new).values() if a > 0]
    problem.set_noise(new, state)
    return all(abs(m) < NOISE_SETTLED for m in moved), redundancy


def fixed_groups(noise: Noise, redundancy: dict[str, float]) -> tuple[str, ...]:
    """Groups that kept their declared sigma."""
    groups = active_groups(noise)
    out = [g for g in groups if redundancy.get(g, 0.0) < MIN_REDUNDANCY]
    return tuple(out + [g for g in GROUPS if g not in groups])


def restore(current: Noise, declared: Noise, groups: tuple[str, ...]) -> Noise:
    """``current`` with the sigmas of ``groups`` set back to the declared ones."""
    return Noise.estimate(
        declared.position_mm if "position" in groups else current.position_mm,
        declared.orientation_deg if "orientation" in groups else current.orientation_deg,
        declared.leg_length_mm if "leg_length" in groups else current.leg_length_mm,
    )
