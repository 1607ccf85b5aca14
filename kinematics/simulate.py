"""Simulation of the accuracy protocol of docs/formats.md (the paper's, made precise).

Per trial: true parameters i.i.d. U(-1, 1) mm; calibration and validation poses,
each an independent Latin hypercube (:func:`latin_hypercube_unit`) in the workspace
scaled by ``scale``; legs are the exact commands that put the true machine at
the true pose; the measured pose gets Gaussian noise plus, per component with
probability 0.05, an impulse of 0.5 mm or 0.05 deg of random sign.

The paper's noise levels are "+-" values; ``sigma_reading`` says whether "+-" is
3 sigma or 1 sigma. Everything is fully determined by ``seed``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.geometry import N_PARAMS, Geometry, Workspace
from kinematics.inverse import leg_lengths
from kinematics.session import Noise, Session

# The paper's "+-" levels: (position mm, orientation deg).
NOISE_LEVELS: dict[str, tuple[float, float]] = {
    "low": (0.01, 0.001),
    "mid": (0.05, 0.005),
    "high": (0.1, 0.01),
}
IMPULSE_PROBABILITY = 0.05
IMPULSE_MM = 0.5
IMPULSE_DEG = 0.05


def noise_for_level(level: str, sigma_reading: float = 3.0) -> Noise:
    """1-sigma noise for a paper level, reading "+-" as ``sigma_reading`` sigma.

    Raises:
        ValueError: for an unknown level or a reading other than 1 or 3.
    """
    if level not in NOISE_LEVELS:
        raise ValueError(f"noise level: unknown {level!r}; known {sorted(NOISE_LEVELS)}")
    if sigma_reading not in (1, 3):
        raise ValueError(f"sigma_reading: must be 3 or 1, got {sigma_reading}")
    pos, ori = NOISE_LEVELS[level]
    return Noise(position_mm=pos / sigma_reading, orientation_deg=ori / sigma_reading)


def latin_hypercube_poses(
    workspace: Workspace, home_pose: np.ndarray, n: int, scale: float, rng: np.random.Generator
) -> np.ndarray:
    """(n, 6) poses (mm, rad), a Latin hypercube in the workspace box scaled by ``scale``."""
    lower, upper = workspace.bounds(home_pose, scale)
    return latin_hypercube_unit(n, 6, rng) * (upper - lower) + lower


def latin_hypercube_unit(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """(n, d) points of a Latin hypercube in the unit cube: each dimension's n strata hit once, jittered.

    The numbers of ``scipy.stats.qmc.LatinHypercube(d, rng=rng).random(n)`` (scrambled, strength 1; the
    test compares them), written out because importing ``scipy.stats`` costs ~1.5 s of every command's
    start. Like scipy's engines it draws from a child of ``rng`` (``rng.spawn``): ``rng``'s own stream
    is not consumed.
    """
    own = rng.spawn(1)[0]
    jitter = own.uniform(size=(n, d))
    strata = np.tile(np.arange(1, n + 1), (d, 1))
    for row in strata:
        own.shuffle(row)
    return (strata.T - jitter) / n


def workspace_poses(geometry: Geometry, n: int, seed: int = 0) -> np.ndarray:
    """(n, 6) seeded Latin-hypercube poses (mm, rad) over the geometry's whole workspace (declared or default)."""
    from kinematics.geometry import workspace_for

    return latin_hypercube_poses(workspace_for(geometry), geometry.home_pose, n, 1.0, np.random.default_rng(seed))


def reachable_poses(
    geometry: Geometry, workspace: Workspace, n: int, scale: float, rng: np.random.Generator, truth: Geometry
) -> np.ndarray:
    """(n, 6) Latin-hypercube poses (mm, rad) whose commands stay inside the declared stroke.

    Without a declared stroke this is :func:`latin_hypercube_poses`. With one, batches are
    drawn and poses whose legs (on the true machine) leave the stroke are dropped, so that a
    simulated campaign never commands what the hardware cannot do.
    """
    if geometry.stroke_mm is None:
        return latin_hypercube_poses(workspace, geometry.home_pose, n, scale, rng)
    low, high = geometry.stroke_mm[:, 0], geometry.stroke_mm[:, 1]
    kept: list[np.ndarray] = []
    count = 0
    for _ in range(50):
        batch = latin_hypercube_poses(workspace, geometry.home_pose, 2 * n, scale, rng)
        legs = leg_lengths(truth, batch)
        batch = batch[np.all((legs >= low) & (legs <= high), axis=1)]
        kept.append(batch)
        count += len(batch)
        if count >= n:
            return np.concatenate(kept)[:n]
    raise ValueError("scale: too few poses of this workspace box lie inside the declared stroke")


def add_measurement_noise(
    poses: np.ndarray,
    noise: Noise,
    rng: np.random.Generator,
    impulse_probability: float = IMPULSE_PROBABILITY,
    impulse_mm: float = IMPULSE_MM,
    impulse_deg: float = IMPULSE_DEG,
) -> tuple[np.ndarray, np.ndarray]:
    """Measured poses: Gaussian noise plus per-component impulses of random sign.

    Args:
        poses: (N, 6) true poses (mm, rad).
        noise: 1-sigma Gaussian noise.
        rng: random generator.
        impulse_probability: per pose component.
        impulse_mm, impulse_deg: impulse magnitudes.

    Returns:
        ((N, 6) measured poses (mm, rad), (N, 6) bool mask of impulses).
    """
    sigma = noise.pose_sigmas
    gaussian = rng.standard_normal(poses.shape) * sigma
    impulses = rng.random(poses.shape) < impulse_probability
    signs = rng.choice([-1.0, 1.0], size=poses.shape)
    magnitude = np.array([impulse_mm] * 3 + [np.deg2rad(impulse_deg)] * 3)
    return poses + gaussian + impulses * signs * magnitude, impulses


@dataclass(frozen=True)
class SimulatedCampaign:
    """One simulated trial.

    Attributes:
        session: calibration samples (noisy poses), nominal geometry.
        validation: validation samples (noisy poses), same form.
        true_parameters: (42,) mm.
        truth: the true machine (nominal with true parameters applied).
        calibration_poses, validation_poses: (N, 6) true poses (mm, rad).
        calibration_impulses: (N, 6) bool, which components got an impulse.
    """

    session: Session
    validation: Session
    true_parameters: np.ndarray
    truth: Geometry
    calibration_poses: np.ndarray
    validation_poses: np.ndarray
    calibration_impulses: np.ndarray


def simulate_campaign(
    nominal: Geometry,
    workspace: Workspace,
    noise: Noise,
    n_samples: int = 50,
    n_validation: int = 30,
    scale: float = 1.0,
    seed: int = 0,
    impulse_probability: float = IMPULSE_PROBABILITY,
    parameter_range_mm: float = 1.0,
    validation_scale: float | None = None,
    calibration_poses: np.ndarray | None = None,
    true_parameters: np.ndarray | None = None,
) -> SimulatedCampaign:
    """Simulate one trial of the accuracy protocol (docs/formats.md).

    Args:
        nominal: the nominal geometry (what the calibration starts from).
        workspace: box about home.
        noise: 1-sigma Gaussian measurement noise of the pose.
        n_samples: calibration poses.
        n_validation: validation poses.
        scale: workspace scale of the calibration (and by default validation) box.
        seed: fixes everything.
        impulse_probability: per pose component; 0 gives Gaussian-only data.
        parameter_range_mm: true parameters are U(-range, range), mm.
        validation_scale: box scale of the validation poses (default ``scale``;
            1 gives the "calibrate small, validate full" extrapolation case).
        calibration_poses: (N, 6) poses (mm, rad) to measure instead of a Latin
            hypercube (e.g. a designed set); ``n_samples`` is then ignored.
        true_parameters: (42,) the machine to simulate (mm), e.g. another campaign of a
            machine simulated before; default drawn from the seed.

    Returns:
        A :class:`SimulatedCampaign`.
    """
    if n_samples < 1 or n_validation < 1:
        raise ValueError("n_samples and n_validation must be at least 1")
    if not 0 < scale <= 10:
        raise ValueError(f"scale: must be in (0, 10], got {scale}")
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-parameter_range_mm, parameter_range_mm, N_PARAMS)
    if true_parameters is not None:  # drawn all the same, so that the rest of the draws do not shift
        theta = np.asarray(true_parameters, dtype=float)
    truth = nominal.with_parameters(theta)
    cal_poses = reachable_poses(nominal, workspace, n_samples, scale, rng, truth)
    if calibration_poses is not None:
        cal_poses = np.array(calibration_poses, dtype=float)
    val_poses = reachable_poses(
        nominal, workspace, n_validation, scale if validation_scale is None else validation_scale, rng, truth
    )
    cal_measured, impulses = add_measurement_noise(cal_poses, noise, rng, impulse_probability)
    val_measured, _ = add_measurement_noise(val_poses, noise, rng, impulse_probability)
    metadata = {"simulated": True, "seed": seed, "scale": scale}
    session = Session(nominal, noise, leg_lengths(truth, cal_poses), cal_measured, metadata)
    validation = Session(
        nominal, noise, leg_lengths(truth, val_poses), val_measured, {**metadata, "role": "validation"}
    )
    return SimulatedCampaign(session, validation, theta, truth, cal_poses, val_poses, impulses)
