"""Pose-set design: choose N poses that carry the most information about the 42 parameters.

Candidates: a Latin hypercube of ``n_candidates`` poses in the workspace box
scaled by ``scale``, kept only where the pose lies inside the geometry's declared
workspace and every leg it commands stays inside the declared stroke (per leg;
narrowed further by an optional ``stroke_mm``): a design never proposes a pose
the hardware may not be commanded to.
Each pose contributes ``A_n^T A_n`` to the Fisher information, ``A_n = W_n G_n``
(6 x 42, whitened leg-parameter Jacobian). Criteria:

* ``d-optimal``: maximise ``log det(F + P)`` (P the prior information, which
  keeps the first steps well-posed);
* ``validation``: minimise the predicted mean squared validation error,
  ``trace(Q (F + P)^-1)``, ``Q = mean_v S_v^T S_v`` over validation poses spread
  over the full workspace (S_v the pose sensitivity; position and orientation
  weighted by their noise sigmas).

Greedy forward selection, then exchange passes (Fedorov): every selected pose
is swapped for the best candidate while that improves the criterion. All
updates are rank-6 (determinant lemma, Woodbury), vectorised over candidates.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from kinematics.bound import pose_sensitivity
from kinematics.condition_design import CONDITION_DESIGN_CANDIDATES, condition_blocks, design_prior, term_sigmas
from kinematics.geometry import N_PARAMS, Geometry, Workspace
from kinematics.inverse import leg_lengths
from kinematics.jacobians import dl_dq, dl_dtheta
from kinematics.leg_noise import whitening_matrices
from kinematics.limits import leg_limits
from kinematics.session import Noise
from kinematics.simulate import latin_hypercube_poses

CRITERIA = ("d-optimal", "validation")


@dataclass(frozen=True)
class Design:
    """A designed pose set.

    Attributes:
        poses: (N, 6) poses (mm, rad).
        criterion: which criterion was optimised.
        log_det: log det(F + P) of the design.
        predicted_rms_mm: predicted RMS position error over the validation poses (mm).
        n_candidates: candidates that satisfied the stroke limits.
        exchanges: accepted exchanges.
        term_sigmas: with condition terms, {term: RMS predicted 1-sigma of its coefficients} of the design and,
            under ``"latin_hypercube"``, of a Latin hypercube of the same size (both at the same conditions).
    """

    poses: np.ndarray
    criterion: str
    log_det: float
    predicted_rms_mm: float
    n_candidates: int
    exchanges: int
    term_sigmas: dict | None = None


def information_blocks(geometry: Geometry, poses: np.ndarray, noise: Noise) -> np.ndarray:
    """(N, 6, 42) whitened Jacobians ``A_n``; the Fisher information is ``sum A_n^T A_n``."""
    return whitening_matrices(geometry, poses, noise) @ dl_dtheta(geometry, poses)


def validation_weight(
    geometry: Geometry, workspace: Workspace, noise: Noise, n: int = 200, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """``Q`` (all six pose components over their sigmas) and ``Q_pos`` (position only, mm^2) over the workspace."""
    poses = latin_hypercube_poses(workspace, geometry.home_pose, n, 1.0, np.random.default_rng(seed))
    S = pose_sensitivity(geometry, poses)  # (n, 6, 42)
    Sw = S / noise.pose_sigmas[None, :, None]
    Q = np.einsum("nki,nkj->ij", Sw, Sw) / n
    Q_pos = np.einsum("nki,nkj->ij", S[:, :3], S[:, :3]) / n
    return Q, Q_pos


def evaluate(A: np.ndarray, P: np.ndarray, Q_pos: np.ndarray) -> tuple[float, float]:
    """(log det(F + P), predicted RMS validation position error in mm) of blocks ``A`` (N, 6, 42)."""
    F = np.einsum("nki,nkj->ij", A, A) + P
    _, logdet = np.linalg.slogdet(F)
    return float(logdet), float(np.sqrt(np.trace(Q_pos @ np.linalg.inv(F))))


def criterion_gains(Finv: np.ndarray, A: np.ndarray, Q: np.ndarray | None) -> np.ndarray:
    """(M,) criterion gain of adding each candidate block ``A`` (M, 6, n) to a design of covariance ``Finv`` (n, n):
    the log-determinant gain, or with ``Q`` (n, n) the decrease of ``trace(Q Finv)`` (larger is better)."""
    B = A @ Finv  # (M, r, n): r = 6 rows per measurement
    D = np.eye(A.shape[1]) + B @ np.swapaxes(A, 1, 2)  # I + A F^-1 A^T
    if Q is None:
        return np.linalg.slogdet(D)[1]
    C = (B @ Q) @ np.swapaxes(B, 1, 2)  # B Q B^T
    return np.einsum("mkk->m", np.linalg.solve(D, C))


def add_block(Finv: np.ndarray, A: np.ndarray) -> np.ndarray:
    """(n, n) the covariance ``Finv`` after the information of one block ``A`` (r, n) is added (Woodbury)."""
    B = A @ Finv
    return Finv - B.T @ np.linalg.solve(np.eye(A.shape[0]) + B @ A.T, B)


def _remove(Finv: np.ndarray, A: np.ndarray) -> np.ndarray:
    B = A @ Finv
    return Finv + B.T @ np.linalg.solve(np.eye(A.shape[0]) - B @ A.T, B)


MAX_CANDIDATE_BATCHES = 20  # a narrow stroke keeps few of the box's poses: draw again, up to this many times


def candidate_poses(
    geometry: Geometry,
    workspace: Workspace,
    n: int,
    scale: float,
    stroke_mm: tuple[float, float] | None,
    seed: int,
) -> np.ndarray:
    """(M, 6) Latin-hypercube poses inside the declared limits and away from singular leg configurations.

    Batches of ``n`` are drawn until ``n`` candidates satisfy the limits (at most
    ``MAX_CANDIDATE_BATCHES``): a narrow declared stroke thins the box, not the design.
    """
    low, high = leg_limits(geometry, stroke_mm)
    rng = np.random.default_rng(seed)
    kept: list[np.ndarray] = []
    for _ in range(MAX_CANDIDATE_BATCHES):
        batch = latin_hypercube_poses(workspace, geometry.home_pose, n, scale, rng)
        kept.append(batch[inside_limits(geometry, batch, low, high)])
        if sum(len(k) for k in kept) >= n:
            break
    return np.concatenate(kept)[:n]


def inside_limits(geometry: Geometry, poses: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(M,) bool: inside the declared workspace, every leg inside [low, high] mm, legs not degenerate."""
    ok = np.ones(len(poses), bool)
    if geometry.workspace is not None:
        ok &= np.all(np.abs(poses - geometry.home_pose) <= geometry.workspace.half_range * (1 + 1e-12), axis=1)
    with np.errstate(all="ignore"):
        legs = leg_lengths(geometry, poses)
        ok &= np.all((legs >= low) & (legs <= high), axis=1)
        # poses where the legs are degenerate (outside any real workspace) are no candidates
        J_cond = np.linalg.cond(dl_dq(geometry, poses))
    return ok & np.isfinite(J_cond) & (J_cond < 1e8)


def _greedy(A: np.ndarray, P: np.ndarray, Q: np.ndarray | None, n_samples: int) -> tuple[list[int], np.ndarray]:
    """Forward selection: the candidate with the best gain, ``n_samples`` times; returns (chosen, (F + P)^-1)."""
    Finv = np.linalg.inv(P)
    chosen: list[int] = []
    available = np.ones(len(A), dtype=bool)
    for _ in range(n_samples):
        gains = np.where(available, criterion_gains(Finv, A, Q), -np.inf)
        k = int(np.argmax(gains))
        chosen.append(k)
        available[k] = False
        Finv = add_block(Finv, A[k])
    return chosen, Finv


def _exchange(
    A: np.ndarray, Finv: np.ndarray, Q: np.ndarray | None, chosen: list[int], passes: int, budget_s: float | None
) -> tuple[list[int], int]:
    """Fedorov exchange: swap each selected pose for the best candidate while that improves the criterion."""
    chosen = list(chosen)
    available = np.ones(len(A), dtype=bool)
    available[chosen] = False
    exchanges = 0
    start = time.monotonic()
    for _ in range(passes):
        improved = False
        for slot in range(len(chosen)):
            if budget_s is not None and time.monotonic() - start > budget_s:
                break
            old = chosen[slot]
            F_minus = _remove(Finv, A[old])
            gains = np.where(available, criterion_gains(F_minus, A, Q), -np.inf)
            k = int(np.argmax(gains))
            loss_old = criterion_gains(F_minus, A[old : old + 1], Q)[0]
            if gains[k] > loss_old * (1 + 1e-9) + 1e-12:
                chosen[slot] = k
                available[k], available[old] = False, True
                Finv = add_block(F_minus, A[k])
                exchanges += 1
                improved = True
        if not improved:
            break
    return chosen, exchanges


def design_poses(
    geometry: Geometry,
    workspace: Workspace,
    noise: Noise,
    n_samples: int,
    scale: float = 1.0,
    criterion: str = "d-optimal",
    n_candidates: int = 2000,
    stroke_mm: tuple[float, float] | None = None,
    prior_sigma_mm: float = 10.0,
    exchange_passes: int = 2,
    seed: int = 0,
    time_budget_s: float | None = None,
    layout=None,
    conditions: np.ndarray | None = None,
    leg_terms: tuple[str, ...] = (),
) -> Design:
    """Choose ``n_samples`` poses by greedy selection and exchange (see the module docstring).

    Args:
        geometry: nominal model.
        workspace: box about home; candidates fill it scaled by ``scale``.
        noise: 1-sigma measurement noise (weights position against orientation).
        n_samples: poses to choose (at least 7).
        scale: workspace scale of the candidates (the measurable region).
        criterion: ``"d-optimal"`` or ``"validation"``.
        n_candidates: size of the candidate Latin hypercube.
        stroke_mm: (min, max) commanded leg length narrowing the declared stroke; candidates outside are dropped.
        prior_sigma_mm: prior of the parameters (regularises the first steps).
        exchange_passes: passes of the exchange over all selected poses.
        seed: candidate draw.
        time_budget_s: stop exchanging after this much time (the greedy design stands).
        layout, conditions: a ParameterLayout with condition terms and the (C, 2) conditions (deg, C) each pose
            is measured at: the full model's information (:mod:`kinematics.condition_design`; d-optimal only).
        leg_terms: order-free leg-space terms (``pitch``, ``stroke``, ``scale``) to design for with the
            parameters (:func:`kinematics.leg_space_design.term_blocks`): ``stroke`` spreads each leg over its
            stroke (d-optimal only; not with ``conditions``).

    Raises:
        ValueError: naming the argument (unknown criterion, too few candidates, ...).
    """
    _check_design_arguments(criterion, n_samples, scale, conditions, leg_terms)
    candidates = candidate_poses(geometry, workspace, n_candidates, scale, stroke_mm, seed)
    if len(candidates) < n_samples:
        raise ValueError(
            f"n_candidates: only {len(candidates)} of {MAX_CANDIDATE_BATCHES * n_candidates} candidate poses lie "
            f"inside the declared workspace and stroke, {n_samples} needed: check the stroke, or use a smaller scale"
        )
    Q, Q_pos = validation_weight(geometry, workspace, noise)
    Qc = None if criterion == "d-optimal" else Q
    P = np.eye(N_PARAMS) / prior_sigma_mm**2
    model = (layout, conditions, leg_terms)
    candidates, A, A_c, P_c = _criterion_information(geometry, candidates, noise, prior_sigma_mm, model)
    chosen, Finv = _greedy(A_c, P_c, Qc, n_samples)
    chosen, exchanges = _exchange(A_c, Finv, Qc, chosen, exchange_passes, time_budget_s)
    sigmas = None if conditions is None else _sigmas(geometry, workspace, noise, A_c[chosen], P_c, (layout, conditions))
    log_det, rms = evaluate(A[chosen], P, Q_pos)
    if not (np.isfinite(log_det) and np.isfinite(rms)):
        raise ValueError("scale: the candidate poses give a singular information matrix; use a smaller scale")
    return Design(candidates[chosen], criterion, log_det, rms, len(candidates), exchanges, sigmas)


def _criterion_information(geometry, candidates, noise, prior_sigma_mm: float, model):
    """(candidates, their parameter blocks A, the criterion's blocks and prior): the parameters' information, or
    the full model's with condition terms (``model``: layout, conditions, leg_terms), or with the leg-space
    terms' coefficients."""
    layout, conditions, leg_terms = model
    A = information_blocks(geometry, candidates, noise)
    A_c, P_c = A, np.eye(N_PARAMS) / prior_sigma_mm**2
    if conditions is not None:
        candidates = candidates[:CONDITION_DESIGN_CANDIDATES]  # each carries C blocks: a bounded cost
        A, A_c = A[: len(candidates)], condition_blocks(geometry, candidates, noise, layout, conditions)
        P_c = design_prior(layout, prior_sigma_mm)
    if leg_terms:
        from kinematics.leg_space_design import TERM_PRIOR_MM, term_blocks

        A_c = np.concatenate([A_c, term_blocks(geometry, candidates, noise, leg_terms)], axis=2)
        P_c = np.diag(np.r_[np.diag(P_c), np.full(A_c.shape[2] - P_c.shape[0], TERM_PRIOR_MM**-2)])
    return candidates, A, A_c, P_c


def _sigmas(geometry, workspace, noise, chosen_blocks: np.ndarray, P: np.ndarray, model) -> dict:
    """The design's term sigmas and, under ``latin_hypercube``, those of a Latin hypercube of the same size that
    can be run, at the same conditions (``model``: the layout and the conditions)."""
    layout, conditions = model
    lhs = candidate_poses(geometry, workspace, len(chosen_blocks), 1.0, None, 1)
    lhs_blocks = condition_blocks(geometry, lhs, noise, layout, conditions)
    return {**term_sigmas(chosen_blocks, P, layout), "latin_hypercube": term_sigmas(lhs_blocks, P, layout)}


def _check_design_arguments(criterion: str, n_samples: int, scale: float, conditions, leg_terms=()) -> None:
    """ValueError naming the argument of :func:`design_poses` that makes the design impossible."""
    from kinematics.leg_space_design import ORDER_FREE_TERMS

    if criterion not in CRITERIA:
        raise ValueError(f"criterion: unknown {criterion!r}; known {list(CRITERIA)}")
    unknown = [t for t in leg_terms if t not in ORDER_FREE_TERMS]
    if unknown:
        hint = " (backlash depends on the order poses are measured in: approach them from both sides)"
        raise ValueError(
            f"leg_terms: {unknown[0]!r} is not one of {', '.join(ORDER_FREE_TERMS)}" + hint * (unknown[0] == "backlash")
        )
    if leg_terms and (conditions is not None or criterion != "d-optimal"):
        raise ValueError("leg_terms: a design for leg-space terms is d-optimal, without condition terms")
    if conditions is not None and criterion != "d-optimal":
        raise ValueError("criterion: with condition terms the design is d-optimal over the full model")
    if n_samples < -(-N_PARAMS // 6):
        raise ValueError(f"n_samples: at least {-(-N_PARAMS // 6)} poses are needed for {N_PARAMS} parameters")
    if not 0 < scale <= 10:
        raise ValueError(f"scale: must be in (0, 10], got {scale}")
