"""Simulated campaigns of one machine across elevations and temperatures (docs/conditions.md).

The machine: the nominal with U(-range, range) mm parameter errors (as
:func:`kinematics.simulate.simulate_campaign`) and condition terms
(:mod:`kinematics.conditions`) about the true reference (0 deg, 20 C): gravity
``a_i, b_i ~ U(-gravity_range, gravity_range)`` mm and expansion coefficients
``alpha_i = thermal_per_k (1 + U(-spread, spread))``. One session per
condition, each a Latin hypercube of poses with the paper's noise and
impulses; held-out sessions at other conditions for validation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinematics.conditions import STEEL_EXPANSION_PER_K, TERMS, ConditionTerms
from kinematics.geometry import N_LEGS, N_PARAMS, Geometry, Workspace
from kinematics.inverse import leg_lengths
from kinematics.session import Noise, Session
from kinematics.simulate import IMPULSE_PROBABILITY, add_measurement_noise, reachable_poses

TRUE_REFERENCE = np.array([0.0, 20.0])  # deg, C: where the true terms vanish (any point would do)
HELD_OUT_CONDITIONS = ((30.0, 12.0), (60.0, 18.0))


@dataclass(frozen=True)
class ConditionsCampaign:
    """A simulated multi-condition campaign.

    Attributes:
        sessions: one calibration Session per condition (conditions set, noisy poses).
        held_out: one validation Session per held-out condition.
        truth: the true geometry; true_parameters: its (42,) errors, mm.
        true_terms: the true condition terms.
        held_out_poses: the true poses (n, 6; mm, rad) of each held-out session.
    """

    sessions: list[Session]
    held_out: list[Session]
    truth: Geometry
    true_parameters: np.ndarray
    true_terms: ConditionTerms
    held_out_poses: list[np.ndarray]


def draw_terms(
    rng: np.random.Generator, terms: Sequence[str], gravity_range_mm: float, thermal_per_k: float, spread: float
) -> ConditionTerms:
    """True condition terms about :data:`TRUE_REFERENCE` (gravity (6, 2) mm, thermal (6,) 1/K)."""
    gravity = rng.uniform(-gravity_range_mm, gravity_range_mm, (N_LEGS, 2))
    thermal = thermal_per_k * (1.0 + rng.uniform(-spread, spread, N_LEGS))
    return ConditionTerms(
        TRUE_REFERENCE.copy(), gravity if "gravity" in terms else None, thermal if "thermal" in terms else None
    )


def _within_stroke(geometry: Geometry, legs: np.ndarray) -> np.ndarray:
    """(N,) rows of commands (N, 6) mm inside the declared stroke (all rows without one)."""
    if geometry.stroke_mm is None:
        return np.ones(legs.shape[0], bool)
    return np.all((legs >= geometry.stroke_mm[:, 0]) & (legs <= geometry.stroke_mm[:, 1]), axis=1)


def poses_within_stroke(
    nominal: Geometry, workspace: Workspace, truth: Geometry, n: int, scale: float, rng, commands_of
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) Latin-hypercube poses (mm, rad) and their commands ``commands_of(poses)`` (n, 6) mm, all inside the
    declared stroke: condition terms (and effects the model lacks) move the commands, so the few they push out of
    the stroke are redrawn.

    Raises:
        ValueError: when 50 batches do not give ``n`` such poses.
    """
    poses, legs = np.empty((0, 6)), np.empty((0, 6))
    for _ in range(50):
        batch = reachable_poses(nominal, workspace, n, scale, rng, truth)
        commands = commands_of(batch)
        keep = _within_stroke(nominal, commands)
        poses, legs = np.concatenate([poses, batch[keep]]), np.concatenate([legs, commands[keep]])
        if poses.shape[0] >= n:
            return poses[:n], legs[:n]
    raise ValueError("conditions: too few poses stay inside the declared stroke at these conditions")


def _poses_and_commands(nominal, workspace, truth, terms, n, scale, condition, rng) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) poses (mm, rad) and their commands (n, 6) mm at ``condition``, all inside the declared stroke."""
    conditions = np.tile(condition, (n, 1))
    return poses_within_stroke(
        nominal,
        workspace,
        truth,
        n,
        scale,
        rng,
        lambda batch: terms.commands_from_static(truth, leg_lengths(truth, batch), conditions),
    )


def _session(nominal, workspace, truth, terms, n, scale, condition, noise, rng, impulse_probability, metadata):
    """(a Session at ``condition``, its true poses (n, 6; mm, rad))."""
    poses, legs = _poses_and_commands(nominal, workspace, truth, terms, n, scale, condition, rng)
    measured, _ = add_measurement_noise(poses, noise, rng, impulse_probability)
    return Session(nominal, noise, legs, measured, metadata, conditions=np.tile(condition, (n, 1))), poses


def simulate_conditions_campaign(
    nominal: Geometry,
    workspace: Workspace,
    noise: Noise,
    conditions: Sequence[tuple[float, float]],
    n_samples: int = 30,
    n_validation: int = 30,
    held_out_conditions: Sequence[tuple[float, float]] = HELD_OUT_CONDITIONS,
    seed: int = 0,
    terms: Sequence[str] = TERMS,
    gravity_range_mm: float = 0.1,
    thermal_per_k: float = STEEL_EXPANSION_PER_K,
    thermal_spread: float = 0.1,
    impulse_probability: float = IMPULSE_PROBABILITY,
    scale: float = 1.0,
    true_parameters: np.ndarray | None = None,
    true_terms: ConditionTerms | None = None,
) -> ConditionsCampaign:
    """Simulate one machine measured at each of ``conditions`` ((elevation deg, temperature C) per session).

    ``terms`` chooses which true terms exist (empty: a machine without condition effects);
    ``true_parameters`` (42,) mm and ``true_terms`` replace the drawn ones (another campaign of a
    machine simulated before). Everything is fixed by ``seed``.
    """
    if not conditions:
        raise ValueError("conditions: give at least one (elevation_deg, temperature_c)")
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-1.0, 1.0, N_PARAMS)
    drawn = draw_terms(rng, terms, gravity_range_mm, thermal_per_k, thermal_spread)
    theta = theta if true_parameters is None else np.asarray(true_parameters, dtype=float)
    truth_terms = drawn if true_terms is None else true_terms
    truth = nominal.with_parameters(theta)

    def sessions(conds, n, role):
        out, poses_out = [], []
        for k, condition in enumerate(conds):
            meta = {"simulated": True, "seed": seed, "session": k, "role": role}
            session, poses = _session(
                nominal,
                workspace,
                truth,
                truth_terms,
                n,
                scale,
                np.array(condition, float),
                noise,
                rng,
                impulse_probability,
                meta,
            )
            out.append(session)
            poses_out.append(poses)
        return out, poses_out

    calibration, _ = sessions(conditions, n_samples, "calibration")
    held_out, held_out_poses = sessions(held_out_conditions, n_validation, "validation")
    return ConditionsCampaign(calibration, held_out, truth, theta, truth_terms, held_out_poses)
