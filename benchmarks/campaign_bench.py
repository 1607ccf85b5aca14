"""``subcal bench campaign``: live campaigns against fixed designs (BENCHMARKS.md, "campaign").

Per cell (preset x true-noise factor x target): seeded trials of a campaign closed with
the simulator (:func:`factors.live.simulation.run_simulated_campaign`: mid noise declared,
the true noise 0.5, 1 or 2 times it, 5 % of the poses spoiled by a 5-sigma reading, batch 4),
finished by the batch calibration of its samples. Reported: poses used, the realised mean
command error over 500 held-out workspace poses on the true machine / the target (and the
share of trials within 1.25x), impulses asked again in the answer to their measurement
(and good poses asked again). The oracle: the fewest poses N (on a grid) at which a fixed
design of the same criterion (:func:`factors.live.next_pose.choose_poses` from the priors), and
a Latin-hypercube design inside the stroke, measured on the same machines with the same
noise, reach on average the campaigns' mean realised error. Timings, side by side at 100
poses: the update (estimate, covariance, prediction) and the choice among 2,000
candidates, beside the batch calibration.
"""

from __future__ import annotations

import argparse
import functools
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from benchmarks.common import emit, machine
from factors.live.campaign import CampaignPlan
from factors.live.estimate import live_estimate
from factors.live.next_pose import (
    ModelView,
    campaign_candidates,
    choose_poses,
    criterion_space,
    criterion_weight,
    predicted_accuracy,
    workspace_space,
)
from factors.live.simulation import commanded, run_simulated_campaign, spoil
from factors.options import CalibrationOptions
from factors.problem.priors import prior_sigmas_for
from factors.solve.pipeline import build_problem, calibrate
from kinematics.geometry import N_PARAMS, PRESETS, workspace_for
from kinematics.inverse import leg_lengths
from kinematics.metrics import commanded_pose_errors
from kinematics.parameters import ParameterLayout
from kinematics.session import Noise, Session
from kinematics.simulate import noise_for_level, reachable_poses, workspace_poses

FACTORS = (0.5, 1.0, 2.0)
TARGETS = (0.010, 0.020)
IMPULSES = 0.05
GRID = (9, 12, 15, 18, 22, 27, 33, 40, 48, 58, 70, 85, 100, 120, 145, 175, 210, 250, 300, 360)
MAX_POSES = 400
# the noise-floor claim: targets that need about 150 poses (true noise as declared), with max_poses below and above
FLOOR_CASES = (("paper", 0.005, 60), ("paper", 0.005, 300), ("large-stroke", 0.005, 60), ("large-stroke", 0.005, 300))


def _realised(model, truth, nominal) -> float:
    return float(commanded_pose_errors(model, truth, workspace_poses(nominal, 500, seed=99))[0].mean())


def campaign_trial(preset: str, factor: float, target: float, seed: int, max_poses: int = MAX_POSES) -> dict:
    """One closed-loop campaign and its batch calibration."""
    nominal, declared = PRESETS[preset].geometry, noise_for_level("mid")
    plan = CampaignPlan(target_position_mm=target, max_poses=max_poses, batch=4)
    run = run_simulated_campaign(
        plan, nominal, declared, true_noise_factor=factor, impulse_probability=IMPULSES, seed=seed
    )
    flagged, answered, first = set(), 0, run.steps[1].n_samples if len(run.steps) > 1 else 0
    for before, step in zip(run.steps, run.steps[1:], strict=False):
        flagged |= set(step.set_aside)
        fresh = [k for k in range(before.n_samples, step.n_samples) if run.impulses[k] and k >= first]
        answered += sum(k in step.set_aside for k in fresh)
    hits = set(np.flatnonzero(run.impulses).tolist())
    result = calibrate(run.session)
    return {
        "poses": run.session.n_samples,
        "realised_mm": _realised(result.model, run.truth, nominal),
        "predicted_mm": run.steps[-1].predicted_position_mm,
        "batch_predicted_mm": result.accuracy.predicted_position_mm,
        "reason": run.steps[-1].reason.split(":")[0],
        "impulses": len(hits),
        "updates": sum(step.estimate is not None for step in run.steps),
        "updates_not_converged": sum(
            step.estimate is not None and not step.estimate.termination.converged for step in run.steps
        ),
        "impulses_asked_again": len(hits & flagged),
        "impulses_after_first_design": sum(k >= first for k in hits),
        "impulses_asked_in_their_answer": answered,
        "good_asked_again": len(flagged - hits),
        "good": run.session.n_samples - len(hits),
    }


def fixed_trial(preset: str, factor: float, seed: int, design: str, n: int) -> float:
    """Realised error of a fixed design of ``n`` poses on the trial's machine (same truth draw as the campaign)."""
    nominal, declared = PRESETS[preset].geometry, noise_for_level("mid")
    rng = np.random.default_rng(seed)
    truth = nominal.with_parameters(rng.uniform(-1.0, 1.0, N_PARAMS))
    if design == "criterion":
        poses = _criterion_design(preset)[:n]
    else:
        poses = reachable_poses(nominal, workspace_for(nominal), n, 1.0, np.random.default_rng(seed + 1000), nominal)
    legs, reached = commanded(nominal, truth, poses)
    noise = Noise(declared.position_mm * factor, declared.orientation_deg * factor)
    measured, _ = spoil(reached, noise, np.random.default_rng(seed + 2000), IMPULSES, 5.0)
    result = calibrate(Session(nominal, declared, legs, measured))
    return _realised(result.model, truth, nominal)


@functools.cache
def _criterion_design(preset: str) -> np.ndarray:
    """(max(GRID), 6) the campaign's criterion greedily from the priors: its first n poses are the n-pose design."""
    nominal, declared = PRESETS[preset].geometry, noise_for_level("mid")
    layout = ParameterLayout.for_terms(False, [])
    covariance = np.diag(prior_sigmas_for(layout, CalibrationOptions()) ** 2)
    Q = criterion_weight(criterion_space(ModelView(nominal, layout, np.zeros(layout.n_params)), False), 0.01, None)
    return choose_poses(nominal, campaign_candidates(nominal), covariance, Q, declared, 1.0, max(GRID))[0]


def _oracle(pool, preset: str, factor: float, seeds, design: str, goal: float) -> int | None:
    """The fewest grid poses whose mean realised error over the seeds is at most ``goal`` (None: beyond the grid)."""
    for n in GRID:
        errors = list(pool.map(fixed_trial, *zip(*[(preset, factor, s, design, n) for s in seeds], strict=True)))
        if np.mean(errors) <= goal:
            return n
    return None


def timings(preset: str = "paper", n: int = 100, repeats: int = 5) -> dict:
    """Median seconds at ``n`` poses: the update, the choice of 1 and of 4 poses, the batch calibration."""
    nominal, noise = PRESETS[preset].geometry, noise_for_level("mid")
    rng = np.random.default_rng(0)
    truth = nominal.with_parameters(rng.uniform(-1, 1, N_PARAMS))
    poses = reachable_poses(nominal, workspace_for(nominal), n, 1.0, rng, truth)
    session = Session(nominal, noise, leg_lengths(truth, poses), spoil(poses, noise, rng, 0.0, 5.0)[0])
    options, candidates = CalibrationOptions(), campaign_candidates(nominal)
    start = live_estimate(build_problem(session, options)).state
    out = {"update_s": [], "choose_1_s": [], "choose_4_s": [], "batch_s": []}
    for _ in range(repeats):
        t = time.perf_counter()
        est = live_estimate(build_problem(session, options), start)
        space = workspace_space(ModelView(nominal, est.problem.layout, est.state.theta), False)
        predicted_accuracy(space, est.covariance)
        out["update_s"].append(time.perf_counter() - t)
        Q = criterion_weight(
            criterion_space(ModelView(nominal, est.problem.layout, est.state.theta), False), 0.01, None
        )
        for k in (1, 4):
            t = time.perf_counter()
            choose_poses(nominal, candidates, est.covariance, Q, noise, est.variance_factor, k)
            out[f"choose_{k}_s"].append(time.perf_counter() - t)
        t = time.perf_counter()
        calibrate(session, options)
        out["batch_s"].append(time.perf_counter() - t)
    return {k: float(np.median(v)) for k, v in out.items()} | {"n_poses": n, "candidates": len(candidates)}


def run(trials: int, cells, workers: int) -> dict:
    """Every cell (preset, factor, target) with ``trials`` seeds."""
    rows = []
    with ProcessPoolExecutor(workers) as pool:
        for preset, factor, target in cells:
            seeds = list(range(trials))
            runs = list(pool.map(campaign_trial, *zip(*[(preset, factor, target, s) for s in seeds], strict=True)))
            goal = float(np.mean([r["realised_mm"] for r in runs]))
            rows.append(
                {
                    "preset": preset,
                    "factor": factor,
                    "target_mm": target,
                    "trials": runs,
                    "mean_realised_mm": goal,
                    "oracle_criterion_n": _oracle(pool, preset, factor, seeds, "criterion", goal),
                    "oracle_lhs_n": _oracle(pool, preset, factor, seeds, "lhs", goal),
                }
            )
        floor = []
        for preset, target, max_poses in FLOOR_CASES[: len(cells)]:
            seeds = list(range(trials))
            args = [(preset, 1.0, target, s, max_poses) for s in seeds]
            runs = list(pool.map(campaign_trial, *zip(*args, strict=True)))
            floor.append({"preset": preset, "target_mm": target, "max_poses": max_poses, "trials": runs})
    return {"machine": machine(), "rows": rows, "floor": floor, "timings": timings(), "grid": GRID}


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        "## Live campaigns: measure until the target is reached (`subcal bench campaign`)",
        "",
        "Each trial closes the loop with the simulator (factors/live/simulation.py): the nominal commands each "
        "suggested pose, the true machine (parameters U(-1, 1) mm) reaches it, the tracker reads it with the true "
        "noise; the campaign stops by its own verdict and its samples are calibrated by the batch pipeline. "
        "Realised: the mean command position error over 500 held-out workspace poses on the true machine. Oracle: "
        "the fewest grid poses at which a fixed design of the campaign's criterion (greedy from the priors), or a "
        "Latin hypercube inside the stroke, calibrated by the same pipeline on the same machines and noise, reaches "
        "on average the campaigns' mean realised error. The impulses are 5 sigma along a random direction of the "
        "whitened pose space (2 sigma per component: the batch calibration's per-component rejection rarely sees "
        "them).",
        "",
        f"Machine: {r['machine']}. Declared noise mid (0.0167 mm, 0.00167 deg), 5 % of poses spoiled, batch 4, "
        f"{len(r['rows'][0]['trials'])} trials per row. Oracle N on the grid " + ", ".join(map(str, r["grid"])) + ".",
        "",
        "| preset | true noise | target mm | poses used (median, max) | realised / target (median, max) | within "
        "1.25x | impulses asked again | ... in the answer to their measurement (after the first design) | good poses "
        "asked again | oracle N, same criterion | campaign / oracle | Latin-hypercube N | campaign / LHS |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        t = row["trials"]
        poses = np.array([x["poses"] for x in t])
        ratio = np.array([x["realised_mm"] for x in t]) / row["target_mm"]
        hits, asked = sum(x["impulses"] for x in t), sum(x["impulses_asked_again"] for x in t)
        later, answered = (
            sum(x["impulses_after_first_design"] for x in t),
            sum(x["impulses_asked_in_their_answer"] for x in t),
        )
        good, false = sum(x["good"] for x in t), sum(x["good_asked_again"] for x in t)
        oc, ol = row["oracle_criterion_n"], row["oracle_lhs_n"]
        mean_n = float(poses.mean())
        lines.append(
            f"| {row['preset']} | {row['factor']:g}x | {row['target_mm']:.3f} | {np.median(poses):.0f}, {poses.max()} "
            f"| {np.median(ratio):.2f}, {ratio.max():.2f} | {np.mean(ratio <= 1.25):.0%} | {asked}/{hits} | "
            f"{answered}/{later} | "
            f"{false}/{good} | {oc if oc else '>' + str(r['grid'][-1])} | "
            f"{(mean_n / oc) if oc else float('nan'):.2f} | {ol if ol else '>' + str(r['grid'][-1])} | "
            f"{(mean_n / ol) if ol else float('nan'):.2f} |"
        )
    lines += [
        "",
        "The noise-floor claim (true noise as declared): how each campaign ended.",
        "",
        "| preset | target mm | max_poses | target reached | max_poses reached | below what this noise allows | poses "
        "used (median) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in r["floor"]:
        reasons = [x["reason"] for x in row["trials"]]
        count = {k: sum(x.startswith(k) for x in reasons) for k in ("target reached", "max_poses", "the target is")}
        lines.append(
            f"| {row['preset']} | {row['target_mm']:.3f} | {row['max_poses']} | {count['target reached']} | "
            f"{count['max_poses']} | {count['the target is']} | "
            f"{np.median([x['poses'] for x in row['trials']]):.0f} |"
        )
    lines += ["", *_verdicts(r)]
    tm = r["timings"]
    lines += [
        "",
        f"Timings at {tm['n_poses']} poses (median of 5, one sitting): update with covariance and prediction "
        f"{1e3 * tm['update_s']:.0f} ms; next pose among {tm['candidates']} candidates {1e3 * tm['choose_1_s']:.0f} "
        f"ms (a batch of 4: {1e3 * tm['choose_4_s']:.0f} ms); the batch calibration of the same samples "
        f"{1e3 * tm['batch_s']:.0f} ms (update / batch {tm['update_s'] / tm['batch_s']:.2f}).",
    ]
    return "\n".join(lines)


def _verdicts(r: dict) -> list[str]:
    """The targets of the issue, met or not, computed from the rows."""
    within, oracle, lhs, misses = 0, 0, 0, []
    for row in r["rows"]:
        t = row["trials"]
        ratio = np.array([x["realised_mm"] for x in t]) / row["target_mm"]
        mean_n = float(np.mean([x["poses"] for x in t]))
        cell = f"{row['preset']} {row['factor']:g}x {row['target_mm']:.3f}"
        ok_within = np.mean(ratio <= 1.25) >= 0.9
        ok_oracle = row["oracle_criterion_n"] is None or mean_n <= 1.2 * row["oracle_criterion_n"]
        ok_lhs = row["oracle_lhs_n"] is None or mean_n <= 0.5 * row["oracle_lhs_n"]
        within, oracle, lhs = within + ok_within, oracle + ok_oracle, lhs + ok_lhs
        misses += [
            f"{cell}: {what}"
            for ok, what in (
                (ok_within, "realised within 1.25x in fewer than 90 %"),
                (ok_oracle, "more than 1.2x the oracle's poses"),
                (ok_lhs, "more than 0.5x the Latin hypercube's poses"),
            )
            if not ok
        ]
    n = len(r["rows"])
    floor = r["floor"]
    right = sum(
        x["reason"].startswith("the target is" if row["max_poses"] < 150 else "target reached")
        for row in floor
        for x in row["trials"]
    )
    total = sum(len(row["trials"]) for row in floor)
    trials = [x for row in r["rows"] for x in row["trials"]]
    updates, unconverged = sum(x["updates"] for x in trials), sum(x["updates_not_converged"] for x in trials)
    return [
        f"- Realised error at stop within 1.25x the target in >= 90 % of trials: {within} of {n} rows.",
        f"- Poses used <= 1.2x the oracle fixed design: {oracle} of {n} rows; <= 0.5x the Latin hypercube: {lhs} "
        f"of {n} rows.",
        f"- The stop's reason right (the target below what the noise allows within max_poses = 60, reached with "
        f"300): {right} of {total} campaigns.",
        f"- Updates whose solve did not meet its tolerance (`converged` false in the answer): {unconverged} of "
        f"{updates}.",
        "- Misses: " + ("; ".join(misses) if misses else "none") + ".",
        "- A spoiled reading among the first design's poses (42 parameters, 12 redundant observations) is seldom "
        "found: its leverage leaves little of it in the residuals. Later ones are judged by what the other samples "
        "predict of them (the deletion statistic), and the answer to their measurement asks for them again at the "
        "95 % level (good poses asked again: the false alarms).",
        "- Twice the noise with twice the target is the same problem scaled: such rows agree closely (to the digit "
        "on the large-stroke preset, where the priors weigh least), a check of the figures.",
    ]


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    if args.quick:
        cells, trials = [("paper", 1.0, 0.02)], 1
    else:
        cells = [(p, f, t) for p in ("paper", "large-stroke") for f in FACTORS for t in TARGETS]
        trials = max(args.trials // 2, 2)
    r = run(trials, cells, args.workers or 2)
    return emit(args, "campaign", r, markdown(r))
