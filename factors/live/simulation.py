"""A live campaign closed with the simulator: the demo (``subcal campaign run --simulate``) and the benchmark.

The simulated machine is the nominal with true parameters; each suggested pose is commanded
as the control software would before calibration (the nominal's inverse kinematics, so the
commands stay inside the declared stroke), the true machine reaches the pose its forward
kinematics gives for those legs, and that pose is measured with the true noise (which may
differ from the declared) and, with probability ``impulse_probability`` per pose, an impulse
of ``impulse_sigma`` sigmas along a random direction of the pose's noise-whitened space (a
spoiled reading).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from factors.live.campaign import CampaignPlan, CampaignStep, campaign_step, first_poses
from factors.live.next_pose import campaign_candidates
from factors.options import CalibrationOptions
from kinematics.forward import forward_kinematics
from kinematics.geometry import N_PARAMS, Geometry
from kinematics.inverse import leg_lengths
from kinematics.session import Noise, Session
from kinematics.simulate_leg_errors import ActuatorError, actuated


@dataclass(frozen=True)
class SimulatedRun:
    """One closed-loop campaign.

    Attributes:
        session: every measured sample (the nominal geometry, the declared noise).
        steps: the answer after each batch (the first: before any measurement).
        impulses: (N,) bool, which samples got an impulse.
        truth: the simulated machine.
    """

    session: Session
    steps: list[CampaignStep]
    impulses: np.ndarray
    truth: Geometry


def spoil(poses: np.ndarray, noise: Noise, rng: np.random.Generator, probability: float, sigmas: float):
    """((N, 6) measured poses (mm, rad) with Gaussian noise and impulses, (N,) bool impulse mask)."""
    sigma = noise.pose_sigmas
    measured = poses + rng.standard_normal(poses.shape) * sigma
    hit = rng.random(len(poses)) < probability
    direction = rng.standard_normal(poses.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return measured + hit[:, None] * sigmas * direction * sigma, hit


def commanded(
    nominal: Geometry,
    truth: Geometry,
    poses: np.ndarray,
    leg_error: np.ndarray | None = None,
    actuators: tuple[ActuatorError, ...] = (),
    sent: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """((N, 6) leg commands (mm), (N, 6) poses the truth reaches with them (mm, rad)) for suggested ``poses``;
    ``leg_error`` (N, 6) mm: what the machine's legs add to each command, independently (or None);
    ``actuators``: the truth's actuator errors, of the commands in the order sent (``sent``: (M, 6) mm before).

    Raises:
        ValueError: when the true machine reaches no pose for a command (a truth far from the nominal).
    """
    legs = leg_lengths(nominal, poses)
    physical = legs
    if actuators:
        history = legs if sent is None else np.concatenate([sent, legs])
        physical = actuated(actuators, history, truth)[history.shape[0] - legs.shape[0] :]
    reached = forward_kinematics(truth, physical if leg_error is None else physical + leg_error, initial=poses)
    if not reached.converged.all():
        raise ValueError("truth: the simulated machine reaches no pose for some commands")
    return legs, reached.poses


def run_simulated_campaign(
    plan: CampaignPlan,
    nominal: Geometry,
    declared: Noise,
    *,
    true_noise_factor: float = 1.0,
    impulse_probability: float = 0.0,
    impulse_sigma: float = 5.0,
    parameter_range_mm: float = 1.0,
    options: CalibrationOptions | None = None,
    truth: Geometry | None = None,
    seed: int = 0,
    on_step: Callable[[CampaignStep], None] | None = None,
    leg_error_mm: float = 0.0,
    actuators: tuple[ActuatorError, ...] = (),
) -> SimulatedRun:
    """Run a campaign to its end against a simulated machine (module docstring).

    Args:
        plan: targets, max_poses and batch.
        nominal: the nominal geometry (its declared stroke and workspace bound the poses).
        declared: the noise the campaign is told; the true noise is ``true_noise_factor`` times it.
        impulse_probability: per pose; impulse_sigma: the impulse's size in sigmas.
        parameter_range_mm: true parameters U(-range, range) (mm).
        options: calibration options (default: 10 mm priors).
        truth: the true machine (default: the nominal with parameters drawn from the seed).
        seed: fixes the truth, the noise and the impulses.
        on_step: called with each answer (progress).
        leg_error_mm: 1-sigma of a leg error the machine adds to every command, independently from command to
            command (the poses reached scatter beyond the instrument's noise), mm.
        actuators: the truth's actuator errors (backlash, pitch, ...: :mod:`kinematics.simulate_leg_errors`),
            of all the campaign's commands in the order sent.
    """
    options = options or CalibrationOptions()
    rng = np.random.default_rng(seed)
    drawn = nominal.with_parameters(rng.uniform(-parameter_range_mm, parameter_range_mm, N_PARAMS))
    truth = drawn if truth is None else truth
    noise = Noise(declared.position_mm * true_noise_factor, declared.orientation_deg * true_noise_factor)
    candidates = campaign_candidates(nominal)
    step = first_poses(plan, nominal, declared, options, "base", candidates)
    planned, steps, state, asked = step.next_poses, [step], None, ()
    legs, measured, hits = np.zeros((0, 6)), np.zeros((0, 6)), np.zeros(0, bool)
    session = Session(nominal, declared, legs, measured)
    while not step.done and len(step.next_poses):
        error = rng.normal(0, leg_error_mm, step.next_poses.shape) if leg_error_mm else None
        command, reached = commanded(nominal, truth, step.next_poses, error, actuators, legs)
        m, hit = spoil(reached, noise, rng, impulse_probability, impulse_sigma)
        legs, measured, hits = np.concatenate([legs, command]), np.concatenate([measured, m]), np.r_[hits, hit]
        session = Session(nominal, declared, legs, measured, {"simulated": True, "seed": seed})
        step = campaign_step(plan, session, options, state, candidates, planned, asked, len(legs) - len(command))
        asked = (*asked, *step.set_aside)
        state = step.estimate.state if step.estimate is not None else state
        steps.append(step)
        if on_step is not None:
            on_step(step)
    return SimulatedRun(session, steps, hits, truth)
