"""``subcal bench verdicts``: how often each verdict subcal prints is wrong (BENCHMARKS.md, "verdicts").

A verdict is a classifier; each is measured against the truth the simulation knows, on the paper
preset and the large-stroke preset (another geometry, legs 650-920 mm), seeded:

* ``usable`` (the quality gate): a calibration is *fit for use* when its realised mean command error
  over held-out workspace poses is within a factor 2 of what its accuracy block predicts
  (``predicted_position_mm``: the claim holds), at most half the nominal's and within a declared required
  accuracy; beside it, the same against what its covariance alone predicts. Scenarios: good data with the noise declared x0.2, x1, x5 (learned, and x0.2 / x5 kept
  with ``estimate_noise`` off); data with no noise at all; angles in radians; positions in metres;
  poses computed from the commands; 40 % of the components corrupted; a machine whose legs have a play of
  0.03 mm, calibrated without the backlash term (with and without a required accuracy of 0.02 mm, which the
  gate holds an inadequate model's widened prediction to) and with it (realised on that machine, the targets
  commanded in their order). A refused input counts as "not usable".
* ``converged``: true when the estimate is within 0.01 posterior sigma of the optimum found with
  generous limits; scenarios: default options, LM limited to one and to two iterations.
* ``changed`` (drift): the same machine calibrated twice (base/base, base/tracker, tracker/base), and
  single-leg slips of 0.05, 0.1 and 0.2 mm between two 50-sample campaigns; the slipped leg named; a tracker
  bumped mid-session; a machine with backlash 0.03 mm, unchanged or slipped, calibrated with and without the
  backlash term.
* ``outlier`` (per sample): impulses of 5 sigma on 5 % of the components against clean samples.
* ``supported`` (condition terms): from ``subcal bench conditions``' protocol, the truth with and
  without terms (fewer trials: four sessions each); the backlash, pitch and stroke terms on one 50-sample
  session of a machine with the error and without.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from benchmarks.common import emit, machine
from factors.drift.compare import compare
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import PRESETS, Geometry
from kinematics.inverse import leg_lengths
from kinematics.metrics import commanded_pose_errors, pose_errors
from kinematics.session import Noise, Session
from kinematics.simulate import noise_for_level, reachable_poses
from kinematics.simulate_leg_errors import ActuatorError, with_leg_error
from kinematics.transforms import invert, matrix_pose, pose_matrix

PRESET_NAMES = ("paper", "large-stroke")
MID = noise_for_level("mid")


@dataclass(frozen=True)
class Trial:
    """One simulated session with what the simulation knows: the true machine, held-out poses, impulses."""

    session: Session
    truth: Geometry
    held_out: np.ndarray
    impulses: np.ndarray


def simulated_trial(
    preset: str,
    seed: int,
    n_samples: int = 50,
    true_sigmas: tuple[float, float] | None = None,
    declared: Noise | None = None,
    impulses: float = 0.05,
    impulse_sigmas: float | None = None,
    machine_seed: int | None = None,
    slip: tuple[int, float] | None = None,
    frame: str = "base",
    moved: bool = False,
) -> Trial:
    """A session of ``preset`` (mm, rad inside): true parameters U(-1, 1) mm drawn from ``machine_seed``
    (default ``seed``), Gaussian pose noise ``true_sigmas`` (mm, deg; default the paper's mid level), impulses
    on ``impulses`` of the components (0.5 mm / 0.05 deg, or ``impulse_sigmas`` sigma), ``declared`` noise
    (default the true one), and ``slip`` = (leg 1-6, mm) added to that leg's length offset. ``frame``
    ``"tracker"``: the poses as a tracker ~1.5 m away measures them (:func:`tracker_placement`; ``moved``: placed
    elsewhere), the noise in the tracker's own components."""
    p = PRESETS[preset]
    theta = np.random.default_rng(10_000 + (seed if machine_seed is None else machine_seed)).uniform(-1, 1, 42)
    if slip is not None:
        theta[7 * (slip[0] - 1) + 3] += slip[1]
    truth = p.geometry.with_parameters(theta)
    rng = np.random.default_rng(seed)
    poses = reachable_poses(p.geometry, p.workspace, n_samples, 1.0, rng, truth)
    held_out = reachable_poses(p.geometry, p.workspace, 60, 1.0, rng, truth)
    pos, ori = true_sigmas if true_sigmas is not None else (MID.position_mm, MID.orientation_deg)
    sigma = np.r_[pos, pos, pos, np.deg2rad([ori, ori, ori])]
    spoiled = rng.random(poses.shape) < impulses
    size = np.r_[0.5, 0.5, 0.5, np.deg2rad([0.05] * 3)] if impulse_sigmas is None else impulse_sigmas * sigma
    exact = poses
    if frame == "tracker":
        X, Y = tracker_placement(seed, moved)
        exact = matrix_pose(invert(X) @ pose_matrix(poses) @ Y)
    measured = exact + rng.standard_normal(poses.shape) * sigma + spoiled * rng.choice([-1.0, 1.0], poses.shape) * size
    noise = declared if declared is not None else Noise(pos, ori)  # noise-free data need a declaration
    legs = leg_lengths(truth, poses)
    session = Session(p.geometry, noise, legs, measured, {"simulated": True, "seed": seed}, frame=frame)
    return Trial(session, truth, held_out, spoiled)


def simulated_session(preset: str, seed: int, **kwargs) -> Session:
    """The session of :func:`simulated_trial`."""
    return simulated_trial(preset, seed, **kwargs).session


def tracker_placement(seed: int, moved: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(base_T_tracker, platform_T_target) (4, 4; mm): a tracker ~1.5 m from the base, turned a few degrees."""
    rng = np.random.default_rng(seed + (777 if moved else 0))
    X = pose_matrix(np.r_[1200.0, -800.0 + (300.0 if moved else 0.0), 500.0, np.deg2rad(rng.uniform(-3, 3, 3))])
    Y = pose_matrix(np.r_[0.0, 0.0, -100.0, np.deg2rad([0.2, -0.1, 0.3])])
    return X, Y


def tracker_view(session: Session, seed: int, moved: bool = False) -> Session:
    """The session's poses as the tracker of :func:`tracker_placement` sees them (noise and all, mapped)."""
    X, Y = tracker_placement(seed, moved)
    return replace(session, poses=matrix_pose(invert(X) @ pose_matrix(session.poses) @ Y), frame="tracker")


def drift_pair(
    preset: str,
    seed: int,
    frame_a: str,
    frame_b: str,
    slip_mm: float,
    leg: int = 1,
    bump_mm: float = 0.0,
    leg_error: tuple[str, float] | None = None,
    terms: list[str] | None = None,
):
    """Two calibrations of one machine (the second after a ``slip_mm`` slip of ``leg``; with ``bump_mm`` the second
    session's tracker bumped along x by that much halfway through, the machine unchanged), in the given frames;
    ``leg_error`` (kind, size): both sessions' machine has that actuator error
    (:func:`kinematics.simulate_leg_errors.with_leg_error`); ``terms``: the calibrations' ``options.terms``."""
    out = []
    for k, frame in enumerate((frame_a, frame_b)):
        slip = (leg, slip_mm) if k == 1 and slip_mm else None
        session = simulated_session(preset, 2 * seed + k, machine_seed=seed, slip=slip, frame=frame)
        if k == 1 and bump_mm:
            poses = session.poses.copy()
            poses[poses.shape[0] // 2 :, 0] += bump_mm
            session = replace(session, poses=poses)
        if leg_error is not None:
            session = with_leg_error(session, leg_error[0], leg_error[1], seed=seed)
        out.append(calibrate(session, CalibrationOptions(terms=terms or [])))
    return tuple(out)


def _realised_mm(model, legs, trial: Trial, leg_error: tuple[str, float] | None) -> float:
    """Mean position error (mm) of the held-out targets commanded in order by ``model`` (with its leg terms
    ``legs``, a :class:`kinematics.leg_terms.LegCorrection` or None) on the true machine, whose legs have the
    actuator error ``leg_error`` (kind, size: :class:`kinematics.simulate_leg_errors.ActuatorError`) or none."""
    if leg_error is None and legs is None:
        return float(commanded_pose_errors(model, trial.truth, trial.held_out)[0].mean())
    commands = leg_lengths(model, trial.held_out)
    commands = commands if legs is None else legs.commands(commands, model.length_scales)
    if leg_error is not None:  # the targets commanded in their order: each leg physically c + e(c)
        commands = commands + ActuatorError(kind=leg_error[0], size=leg_error[1]).error(commands, model)
    reached = forward_kinematics(trial.truth, commands, initial=trial.held_out)
    return float(np.nanmean(np.where(reached.converged, pose_errors(reached.poses, trial.held_out)[0], np.nan)))


def _fit_for_use(result, trial: Trial, leg_error: tuple[str, float] | None = None) -> dict[str, bool]:
    """Whether the realised mean command error is within a factor 2 of the claim, at most 0.5x the nominal's and
    within a declared required accuracy (on a machine whose legs have ``leg_error``, when given): ``fit`` against
    the accuracy block's prediction (the claim the result makes), ``fit_covariance`` against the covariance's."""
    realised = _realised_mm(result.model, result.leg_correction(), trial, leg_error)
    nominal = _realised_mm(result.nominal, None, trial, leg_error)
    predicted = result.predicted_command_errors(n_poses=100, n_draws=300)
    if predicted is None:
        return {"fit": False, "fit_covariance": False}
    required = result.options.required_accuracy_mm
    good = realised <= 0.5 * nominal and (required is None or realised <= required)
    claims = {"fit": result.accuracy.predicted_position_mm, "fit_covariance": predicted[1].mean()}
    return {key: bool(good and 0.5 * claim <= realised <= 2 * claim) for key, claim in claims.items()}


USABLE_SCENARIOS = {
    "good, declared x1": {},
    "good, declared x0.2": {"declared_factor": 0.2},
    "good, declared x5": {"declared_factor": 5.0},
    "good, declared x0.2 kept": {"declared_factor": 0.2, "estimate_noise": False},
    "good, declared x5 kept": {"declared_factor": 5.0, "estimate_noise": False},
    "no noise at all": {"noise_free": True},
    "angles in radians": {"mistake": "radians"},
    "positions in metres": {"mistake": "metres"},
    "poses computed from the commands": {"mistake": "computed"},
    "40 % corrupted": {"impulses": 0.4},
    # a machine whose legs have a play (issue 30): the model without the term, and with it
    "backlash 0.03 mm": {"leg_error": ("backlash", 0.03)},
    "backlash 0.03 mm, 0.02 mm required": {"leg_error": ("backlash", 0.03), "required_mm": 0.02},
    "backlash 0.03 mm, backlash term": {"leg_error": ("backlash", 0.03), "terms": ["backlash"]},
}


def _usable_case(preset: str, seed: int, spec: dict) -> dict:
    factor = spec.get("declared_factor", 1.0)
    declared = Noise(MID.position_mm * factor, MID.orientation_deg * factor)
    sigmas = (0.0, 0.0) if spec.get("noise_free") else None
    trial = simulated_trial(preset, seed, true_sigmas=sigmas, declared=declared, impulses=spec.get("impulses", 0.05))
    session = trial.session
    mistake = spec.get("mistake")
    if mistake == "radians":
        session = replace(session, poses=session.poses * np.r_[1, 1, 1, np.pi / 180 * np.ones(3)])
    elif mistake == "metres":
        session = replace(session, poses=session.poses * np.r_[1e-3, 1e-3, 1e-3, 1, 1, 1])
    elif mistake == "computed":
        session = replace(session, leg_lengths=leg_lengths(session.geometry, session.poses))
    leg_error = spec.get("leg_error")
    if leg_error is not None:
        session = with_leg_error(session, leg_error[0], leg_error[1], seed=seed)
    options = CalibrationOptions(
        estimate_noise=spec.get("estimate_noise", True),
        terms=spec.get("terms", []),
        required_accuracy_mm=spec.get("required_mm"),
    )
    try:
        result = calibrate(session, options)
    except InputError:
        return {"usable": False, "fit": False, "fit_covariance": False, "refused": True}
    fit = _fit_for_use(result, trial, leg_error) if mistake is None else {"fit": False, "fit_covariance": False}
    return {"usable": result.usable, **fit, "refused": False}


def _converged_case(preset: str, seed: int, spec: dict) -> dict:
    trial = simulated_trial(preset, seed, impulses=0.0)
    reference = calibrate(trial.session, CalibrationOptions(method="least-squares", max_iterations=1000))
    r = calibrate(trial.session, CalibrationOptions(method="least-squares", **spec))
    d = r.theta - reference.theta
    distance = float(np.sqrt(d @ np.linalg.lstsq(reference.covariance, d, rcond=1e-12)[0]))
    return {"said": r.converged, "truth": bool(distance < 0.01), "distance_sigma": distance}


CONVERGED_SCENARIOS = {
    "default options": {},
    "LM limited to 1 iteration": {"max_iterations": 1},
    "LM limited to 2 iterations": {"max_iterations": 2},
}


def _drift_case(preset: str, seed: int, spec: dict) -> dict:
    leg = 1 + seed % 6
    frames, slip = spec["frames"], spec.get("slip", 0.0)
    a, b = drift_pair(
        preset, seed, frames[0], frames[1], slip, leg, spec.get("bump", 0.0), spec.get("leg_error"), spec.get("terms")
    )
    d = compare(a, b)
    named = d.attribution["leg"] == leg and d.attribution["explains"]
    return {"said": d.changed, "truth": slip > 0, "named": bool(named), "p": d.p_value, "cannot_tell": d.cannot_tell}


DRIFT_SCENARIOS = {
    "unchanged, base -> base": {"frames": ("base", "base")},
    "unchanged, base -> tracker": {"frames": ("base", "tracker")},
    "unchanged, tracker -> base": {"frames": ("tracker", "base")},
    "slip 0.05 mm, base -> base": {"frames": ("base", "base"), "slip": 0.05},
    "slip 0.1 mm, base -> base": {"frames": ("base", "base"), "slip": 0.1},
    "slip 0.2 mm, base -> base": {"frames": ("base", "base"), "slip": 0.2},
    "slip 0.1 mm, base -> tracker": {"frames": ("base", "tracker"), "slip": 0.1},
    "unchanged, tracker bumped 0.1 mm in B": {"frames": ("base", "base"), "bump": 0.1},
    # a machine whose legs have backlash (issue 30): without the term both models fail their checks; with it
    "unchanged, backlash 0.03 mm": {"frames": ("base", "base"), "leg_error": ("backlash", 0.03)},
    "slip 0.1 mm, backlash 0.03 mm": {"frames": ("base", "base"), "slip": 0.1, "leg_error": ("backlash", 0.03)},
    "unchanged, backlash 0.03 mm, backlash term": {
        "frames": ("base", "base"),
        "leg_error": ("backlash", 0.03),
        "terms": ["backlash"],
    },
    "slip 0.1 mm, backlash 0.03 mm, backlash term": {
        "frames": ("base", "base"),
        "slip": 0.1,
        "leg_error": ("backlash", 0.03),
        "terms": ["backlash"],
    },
}


def _outlier_case(preset: str, seed: int, spec: dict) -> dict:
    trial = simulated_trial(preset, seed, impulse_sigmas=5.0)
    r = calibrate(trial.session)
    spoiled = trial.impulses.any(axis=1)
    flagged = r.outliers
    return {
        "clean": int((~spoiled).sum()),
        "false": int((flagged & ~spoiled).sum()),
        "spoiled": int(spoiled.sum()),
        "missed": int((~flagged & spoiled).sum()),
    }


# the leg terms' rows: per term, the sizes of its machines (mm; 0: none), one session each
LEG_TERM_SIZES = {"backlash": (0.03, 0.02, 0.0), "pitch": (0.03, 0.0), "stroke": (0.15, 0.0)}


def leg_term_rates(trials: int) -> dict[str, dict[str, float]]:
    """Per leg term and size (mm, keyed by its text): the share of one-session calibrations (paper, 50 poses in a
    random order, mid noise with impulses) of a machine with that error (``with_leg_error``: the pitch at a 5 mm
    lead, the stroke over the session's range) asked for that term that report it supported."""
    out: dict[str, dict[str, float]] = {}
    for term, sizes in LEG_TERM_SIZES.items():
        options = CalibrationOptions(terms=[term], pitch_lead_mm=5.0 if term == "pitch" else None)
        for size in sizes:
            supported = []
            for k in range(trials):
                session = simulated_session("paper", 950 + k)
                session = with_leg_error(session, term, size, seed=k) if size else session
                supported.append(calibrate(session, options).leg_terms.tests[0].supported)
            out.setdefault(term, {})[f"{size:g}"] = float(np.mean(supported))
    return out


def _task(task: tuple) -> tuple:
    kind, preset, name, seed = task
    case = {"usable": _usable_case, "converged": _converged_case, "changed": _drift_case, "outlier": _outlier_case}
    specs = {
        "usable": USABLE_SCENARIOS,
        "converged": CONVERGED_SCENARIOS,
        "changed": DRIFT_SCENARIOS,
        "outlier": {"5-sigma impulses on 5 %": {}},
    }
    return task, case[kind](preset, seed, specs[kind][name])


def run(trials: int, workers: int | None = None) -> dict:
    """Every scenario x preset x seed (process pool); the rates per scenario."""
    tasks = []
    for kind, specs in (
        ("usable", USABLE_SCENARIOS),
        ("converged", CONVERGED_SCENARIOS),
        ("changed", DRIFT_SCENARIOS),
        ("outlier", {"5-sigma impulses on 5 %": {}}),
    ):
        tasks += [(kind, preset, name, 500 + k) for preset in PRESET_NAMES for name in specs for k in range(trials)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        done = list(pool.map(_task, tasks, chunksize=4))
    cells: dict = {}
    for (kind, preset, name, _), out in done:
        cells.setdefault(kind, {}).setdefault(preset, {}).setdefault(name, []).append(out)
    from benchmarks.verdicts_summary import term_rates

    few = max(2, trials // 4)
    return {
        "machine": machine(),
        "trials": trials,
        "cells": cells,
        "terms": term_rates(few),
        "leg_terms": leg_term_rates(trials),
        "leg_term_trials": trials,
    }


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    from benchmarks.verdicts_summary import markdown

    r = run(trials=3 if args.quick else args.trials, workers=args.workers)
    return emit(args, "verdicts", r, markdown(r))
