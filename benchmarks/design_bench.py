"""``subcal bench design``: designed poses against Latin hypercube poses of the same count.

Both by the predicted RMS validation error of the design (Cramer-Rao, full
workspace) and by simulation: calibrate (subcal robust) on each pose set with
the accuracy protocol's noise (docs/formats.md), validate over the full workspace, 10 paired trials.
Also: how many designed poses match the predicted accuracy of 50 LHS poses.
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.common import emit, machine
from factors.solve.pipeline import calibrate
from kinematics.design import design_poses, evaluate, information_blocks, validation_weight
from kinematics.geometry import PRESETS
from kinematics.metrics import commanded_pose_errors
from kinematics.simulate import latin_hypercube_poses, noise_for_level, simulate_campaign

COUNTS = (20, 30, 40, 50)


def run(trials: int = 10, counts=COUNTS, scale: float = 1.0) -> dict:
    """Compare designed and LHS pose sets of each count."""
    p = PRESETS["paper"]
    noise = noise_for_level("mid", 3)
    P = np.eye(42) / 100
    _, Q_pos = validation_weight(p.geometry, p.workspace, noise)
    rows = []
    designs = {n: design_poses(p.geometry, p.workspace, noise, n, scale=scale) for n in range(10, 51, 2)}
    lhs50 = np.mean(
        [
            evaluate(
                information_blocks(
                    p.geometry,
                    latin_hypercube_poses(p.workspace, p.geometry.home_pose, 50, scale, np.random.default_rng(s)),
                    noise,
                ),
                P,
                Q_pos,
            )[1]
            for s in range(20)
        ]
    )
    matching = min((n for n, d in designs.items() if d.predicted_rms_mm <= lhs50), default=None)
    for n in counts:
        d = designs[n]
        sim = {"designed": [], "lhs": []}
        predicted_lhs = []
        for t in range(trials):
            lhs_poses = latin_hypercube_poses(
                p.workspace, p.geometry.home_pose, n, scale, np.random.default_rng(100 + t)
            )
            predicted_lhs.append(evaluate(information_blocks(p.geometry, lhs_poses, noise), P, Q_pos)[1])
            for name, poses in (("designed", d.poses), ("lhs", lhs_poses)):
                c = simulate_campaign(
                    p.geometry,
                    p.workspace,
                    noise,
                    scale=scale,
                    seed=1 + t,
                    calibration_poses=poses,
                    validation_scale=1.0,
                )
                r = calibrate(c.session)
                pos, _ = commanded_pose_errors(r.model, c.truth, c.validation_poses)
                sim[name].append(pos.mean())
        rows.append(
            {
                "samples": n,
                "predicted_rms_designed_mm": d.predicted_rms_mm,
                "predicted_rms_lhs_mm": float(np.mean(predicted_lhs)),
                "simulated_mean_designed_mm": float(np.mean(sim["designed"])),
                "simulated_mean_lhs_mm": float(np.mean(sim["lhs"])),
            }
        )
    return {
        "machine": machine(),
        "trials": trials,
        "scale": scale,
        "rows": rows,
        "predicted_rms_lhs50_mm": float(lhs50),
        "designed_count_matching_lhs50": matching,
    }


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        "## Pose-set design (`subcal bench design`)",
        "",
        f"Machine: {r['machine']}. D-optimal greedy exchange design over 2,000 candidates (workspace scale "
        f"{r['scale']:g}) against Latin hypercube sets of the same count; mid noise, +- = 3 sigma. Predicted = "
        "Cramer-Rao RMS position error over the full workspace; simulated = subcal robust, mean validation "
        f"position error over the full workspace, {r['trials']} paired trials (same truth and noise draws).",
        "",
        "| poses | predicted, designed | predicted, LHS | simulated, designed | simulated, LHS |",
        "|---:|---:|---:|---:|---:|",
    ]
    for row in r["rows"]:
        lines.append(
            f"| {row['samples']} | {row['predicted_rms_designed_mm']:.4f} mm | {row['predicted_rms_lhs_mm']:.4f} mm "
            f"| {row['simulated_mean_designed_mm']:.4f} mm | {row['simulated_mean_lhs_mm']:.4f} mm |"
        )
    lines += [
        "",
        f"50 Latin hypercube poses predict {r['predicted_rms_lhs50_mm']:.4f} mm; "
        f"{r['designed_count_matching_lhs50']} designed poses predict as well or better.",
    ]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(trials=2 if args.quick else 10, counts=(20,) if args.quick else COUNTS)
    return emit(args, "design", r, markdown(r))
