"""Machines the calibration model does not describe: a simulator of our own for the adequacy checks.

Every truth here has the model's condition terms (per-leg gravity and thermal
curves, :mod:`kinematics.simulate_conditions`) *and* one effect the model
lacks, computed from its physics and independently of the estimator's code:

* ``control``: nothing more (the model is exact);
* ``statics``: the legs' axial compliance under the payload's weight
  (:mod:`kinematics.statics`; mass at a centre of mass ``offset_mm`` above the
  platform origin; compliance set so that the sag at home at 90 deg is ``size``
  mm): each leg shortens by ``c_i f_i(q, el)``;
* ``height_gravity``: the per-leg gravity curve grows with the platform's height,
  ``(1 + size (z - z_home) / z_half)`` times the true gravity term;
* ``session_gradient``: a temperature gradient across the platform that changes
  from session to session (``size`` K from one side to the other, in a random
  direction per session): leg i expands by ``alpha_i dT_i |L_i|``;
* ``plates``: the base and platform rings expand with ``beta = size`` (1/K)
  about the true reference temperature (the joints scaled about their frames' origins, exactly, so the
  legs a pose needs change by ``|L'| - |L|``), the legs with their own ``alpha_i``;
* ``drift``: the tracker drifts linearly during each session, by ``size`` mm (and
  ``size`` mdeg per mm in orientation) from the first sample to the last, in a
  random direction per session (a measurement effect: the machine is exact);
* ``tracker_scale``: measured positions scaled by ``1 + size`` about the base origin;
* ``tracker_bump``: the tracker knocked mid-session: from the middle sample on, the measured positions
  move by ``size`` mm in a random direction per session (a measurement effect);
* the actuator errors of :mod:`kinematics.simulate_leg_errors`, of the commands in the order they are sent
  (per session; each held-out target set is one): ``backlash``, a play of ``+-size`` mm in each leg's nut
  (:func:`kinematics.simulate_leg_errors.play_reached`: after a move a leg lags its command by ``size``);
  ``pitch``, ``stroke``, ``scale``, ``warming``: at command ``c`` a leg's physical length is ``c + e(c)``
  (the stroke error's range is the declared stroke when there is one, else the commands' own).

Leg-length changes ``d`` (N, 6) mm add to the physical length a command gives:
the command of pose q is the model-form command less ``d / s_i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from kinematics.conditions import ConditionTerms
from kinematics.forward import forward_kinematics
from kinematics.geometry import N_PARAMS, Geometry, Workspace, workspace_for
from kinematics.inverse import leg_lengths, leg_lengths_at
from kinematics.metrics import pose_errors
from kinematics.session import Noise, Session
from kinematics.simulate import IMPULSE_PROBABILITY, add_measurement_noise, reachable_poses
from kinematics.simulate_conditions import HELD_OUT_CONDITIONS, draw_terms, poses_within_stroke
from kinematics.simulate_leg_errors import (
    LEG_ERROR_KINDS,
    STROKE_KINDS,
    ActuatorError,
    play_commands,
    workspace_stroke,
)
from kinematics.statics import load_basis

ACTUATOR_KINDS = LEG_ERROR_KINDS
KINDS = (
    "control",
    "statics",
    "height_gravity",
    "session_gradient",
    "plates",
    "drift",
    "tracker_scale",
    "tracker_bump",
    *ACTUATOR_KINDS,
)
ACTUATOR_ROUNDS = 6  # fixed-point rounds of c = c0 - e(c): contraction 2 pi size / lead (~0.04) per round
# the default size of each effect (its unit in the module docstring)
DEFAULT_SIZES = {
    "control": 0.0,
    "statics": 0.1,
    "height_gravity": 1.0,
    "session_gradient": 4.0,
    "plates": 2.3e-5,
    "drift": 0.07,
    "tracker_scale": 5e-5,
    "tracker_bump": 0.1,
    "backlash": 0.03,
    "pitch": 0.03,
    "stroke": 0.15,
    "stroke-cubic": 0.15,
    "scale": 4e-4,
    "warming": 3.0,
}
STATICS_COM_OFFSET_MM = 300.0


@dataclass(frozen=True)
class MismatchTruth:
    """A true machine: geometry, model-form terms and one effect the model lacks (module docstring).

    Attributes:
        kind: one of :data:`KINDS`; size: the effect's size (unit per kind).
        geometry: the true geometry; terms: its model-form condition terms.
        compliance: (6,) mm/N (``statics``), else None.
        seed: fixes the per-session draws (gradient and drift directions).
        stroke_mm: (6, 2) mm the range a ``stroke`` error curves over (the declared stroke, else the nominal's
            legs over the workspace's corners: one curve for every command set), else None.
    """

    kind: str
    size: float
    geometry: Geometry
    terms: ConditionTerms
    compliance: np.ndarray | None = None
    seed: int = 0
    stroke_mm: np.ndarray | None = None

    def _session_rng(self, session: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, 7919, session])

    def leg_changes(self, poses: np.ndarray, conditions: np.ndarray, session: int) -> np.ndarray:
        """(N, 6) mm the effect adds to the physical legs at poses (N, 6; mm, rad) and conditions (N, 2)."""
        g = self.geometry
        if self.kind == "statics":
            f = load_basis(g, poses, conditions[:, 0]) @ np.array([1.0, 0.0, 0.0, STATICS_COM_OFFSET_MM])
            return -self.compliance * f
        if self.kind == "height_gravity":
            offsets, _ = self.terms.length_changes(conditions)
            z_half = workspace_for(g).half_range[2]
            return offsets * self.size * (poses[:, 2:3] - g.home_pose[2]) / z_half
        if self.kind == "session_gradient":
            direction = self._session_rng(session).normal(size=2)
            direction /= np.linalg.norm(direction)
            middle = 0.5 * (g.base_joints[:, :2] + g.platform_joints[:, :2])  # (6, 2) mm
            radius = np.linalg.norm(middle, axis=1).max()
            dT = 0.5 * self.size * (middle @ direction) / radius  # K, +-size/2 across the platform
            return self.terms.thermal * dT * np.linalg.norm(_legs(g, poses), axis=-1)
        if self.kind == "plates":
            # the joints move apart: the pose needs a leg longer by |L'| - |L|, as if the leg had shrunk by that
            dT = conditions[:, 1:2, None] - self.terms.reference[1]
            scaled = _legs(g, poses, 1.0 + self.size * dT)
            return np.linalg.norm(_legs(g, poses), axis=-1) - np.linalg.norm(scaled, axis=-1)
        return np.zeros((poses.shape[0], 6))

    def measured(self, poses: np.ndarray, session: int) -> np.ndarray:
        """(N, 6) what an exact instrument reads at the true poses (N, 6) in sample order (mm, rad)."""
        out = poses.copy()
        if self.kind == "drift" and poses.shape[0] > 1:
            direction = self._session_rng(session).normal(size=6)
            direction[:3] *= self.size / np.linalg.norm(direction[:3])
            direction[3:] *= np.deg2rad(1e-3 * self.size) / np.linalg.norm(direction[3:])
            out += np.linspace(0.0, 1.0, poses.shape[0])[:, None] * direction
        if self.kind == "tracker_scale":
            out[:, :3] *= 1.0 + self.size
        if self.kind == "tracker_bump":
            direction = self._session_rng(session).normal(size=3)
            out[poses.shape[0] // 2 :, :3] += self.size * direction / np.linalg.norm(direction)
        return out

    def actuator_errors(self, commands: np.ndarray) -> np.ndarray:
        """(N, 6) mm what the actuators add to commands (N, 6) mm sent in this order (zero but for the actuator
        kinds; module docstring)."""
        if self.kind not in ACTUATOR_KINDS:
            return np.zeros_like(commands)
        error = ActuatorError(kind=self.kind, size=self.size, seed=self.seed)
        return error.physical(commands, self.geometry, self.stroke_mm) - commands

    def commands(self, poses: np.ndarray, conditions: np.ndarray, session: int) -> np.ndarray:
        """(N, 6) mm the commands that put the true machine at poses (N, 6) at conditions (N, 2)."""
        static = leg_lengths(self.geometry, poses) - self.leg_changes(poses, conditions, session) / (
            self.geometry.length_scales
        )
        ideal = self.terms.commands_from_static(self.geometry, static, conditions)
        if self.kind == "backlash":
            return play_commands(ideal, self.size)
        commands = ideal
        for _ in range(ACTUATOR_ROUNDS if self.kind in ACTUATOR_KINDS else 0):
            commands = ideal - self.actuator_errors(commands)
        return commands

    def reached(self, commands: np.ndarray, conditions: np.ndarray, initial: np.ndarray, session: int) -> np.ndarray:
        """(N, 6) poses (mm, rad) the true machine reaches for commands (N, 6) at conditions (N, 2).

        The effect depends on the pose: a fixed point from ``initial`` (the changes are micrometres, so three
        rounds settle it to well below a nanometre).
        """
        physical = commands + self.actuator_errors(commands)
        static = self.terms.static_from_commands(self.geometry, physical, conditions)
        q = initial
        for _ in range(4):
            d = self.leg_changes(q, conditions, session) / self.geometry.length_scales
            q = forward_kinematics(self.geometry, static + d, initial=q).poses
        return q


def _legs(g: Geometry, poses: np.ndarray, joint_scale: np.ndarray | float = 1.0) -> np.ndarray:
    """(N, 6, 3) leg vectors with the joints (both rings, about their frames' origins) scaled by (N, 1, 1)."""
    from kinematics.rotations import rpy_to_matrix

    R = rpy_to_matrix(poses[:, 3:])
    scale = np.broadcast_to(np.asarray(joint_scale, dtype=float), (poses.shape[0], 1, 1))
    platform = np.einsum("njk,ik->nij", R, g.platform_joints) * scale
    return poses[:, None, :3] + platform - g.base_joints[None] * scale


def draw_truth(nominal: Geometry, kind: str, seed: int, size: float | None = None) -> MismatchTruth:
    """A seeded true machine of ``kind``: U(-1, 1) mm parameter errors, model-form gravity (+-0.1 mm) and
    thermal (1.2e-5 /K +- 10 %) terms about (0 deg, 20 C), and the effect at ``size`` (default per kind)."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    rng = np.random.default_rng([seed, 104729])
    theta = rng.uniform(-1.0, 1.0, N_PARAMS)
    terms = draw_terms(rng, ("gravity", "thermal"), 0.1, 1.2e-5, 0.1)
    size = DEFAULT_SIZES[kind] if size is None else float(size)
    truth = MismatchTruth(kind, size, nominal.with_parameters(theta), terms, seed=seed)
    if kind in STROKE_KINDS:  # the nominal's range: the true machine's commands curve over one range
        stroke = nominal.stroke_mm if nominal.stroke_mm is not None else workspace_stroke(nominal)
        return replace(truth, stroke_mm=np.asarray(stroke, dtype=float))
    if kind != "statics":
        return truth
    home = nominal.home_pose[None]
    f = load_basis(truth.geometry, home, np.array([90.0])) @ np.array([1.0, 0.0, 0.0, STATICS_COM_OFFSET_MM])
    compliance = size / np.abs(f).mean() * (1.0 + rng.uniform(-0.1, 0.1, 6))
    return replace(truth, compliance=compliance)


@dataclass(frozen=True)
class MismatchCampaign:
    """Sessions of a mismatch truth and held-out targets.

    Attributes:
        truth: the machine.
        sessions: one calibration Session per condition.
        held_out_conditions: (H, 2) conditions of the held-out targets; held_out_poses: (H, M, 6) targets.
    """

    truth: MismatchTruth
    sessions: list[Session]
    held_out_conditions: np.ndarray
    held_out_poses: np.ndarray


def simulate_mismatch_campaign(
    nominal: Geometry,
    workspace: Workspace,
    noise: Noise,
    truth: MismatchTruth,
    conditions: Sequence[tuple[float, float]],
    n_samples: int = 30,
    n_held_out: int = 60,
    held_out_conditions: Sequence[tuple[float, float]] = HELD_OUT_CONDITIONS,
    seed: int = 0,
    impulse_probability: float = IMPULSE_PROBABILITY,
) -> MismatchCampaign:
    """One session of ``n_samples`` Latin-hypercube poses (inside the declared stroke) per condition, measured
    with ``noise`` and the paper's impulses, and ``n_held_out`` held-out targets per held-out condition.

    The truth's model-form terms are moved to vanish at the mean of ``conditions`` (as the model's do).
    """
    rng = np.random.default_rng([seed, 15485863])
    # the model's terms vanish at the data's mean conditions: a truth of the model's form does too (about any
    # other reference the thermal term would carry a length-scale error the 42 parameters lack)
    reference = np.asarray(conditions, float).reshape(-1, 2).mean(axis=0)
    truth = replace(truth, terms=replace(truth.terms, reference=reference))
    sessions = []
    for k, condition in enumerate(conditions):
        c = np.tile(np.asarray(condition, float), (n_samples, 1))
        poses, legs = poses_within_stroke(
            nominal, workspace, truth.geometry, n_samples, 1.0, rng, lambda batch, c=c, k=k: truth.commands(batch, c, k)
        )
        if truth.kind in ACTUATOR_KINDS:  # the commands as the session sends them, in order (backlash, warming)
            legs = truth.commands(poses, c, k)
        measured, _ = add_measurement_noise(truth.measured(poses, k), noise, rng, impulse_probability)
        metadata = {"simulated": True, "truth": truth.kind, "seed": seed, "session": k}
        sessions.append(Session(nominal, noise, legs, measured, metadata, conditions=c))
    held = np.array(held_out_conditions, float).reshape(-1, 2)
    targets = np.stack([reachable_poses(nominal, workspace, n_held_out, 1.0, rng, truth.geometry) for _ in held])
    return MismatchCampaign(truth, sessions, held, targets)


def held_out_errors(
    campaign: MismatchCampaign, model: Geometry, terms: ConditionTerms | None
) -> tuple[np.ndarray, np.ndarray]:
    """((H*M,) position mm, (H*M,) orientation rad) command errors of ``model`` (and its terms) on the truth.

    Each held-out target is commanded at its condition and reached by the true machine (a new session for the
    per-session effects: index ``len(sessions) + h``); measurement effects do not enter.
    """
    position, orientation = [], []
    for h, (condition, targets) in enumerate(zip(campaign.held_out_conditions, campaign.held_out_poses, strict=True)):
        c = np.tile(condition, (targets.shape[0], 1))
        commands = leg_lengths_at(model, targets, terms, c)
        reached = campaign.truth.reached(commands, c, targets, len(campaign.sessions) + h)
        p, o = pose_errors(reached, targets)
        position.append(p)
        orientation.append(o)
    return np.concatenate(position), np.concatenate(orientation)
