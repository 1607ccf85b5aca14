"""``subcal bench kinematics``: IK of 100,000 poses and FK of 10,000, with round-trip error."""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.common import best_time, emit, machine
from kinematics.forward import forward_kinematics
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.metrics import pose_errors

IK_POSES = 100_000
FK_POSES = 10_000


def run() -> dict:
    """Measure IK and FK on the paper preset over its full workspace (seeded)."""
    preset = PRESETS["paper"]
    geometry = preset.geometry.with_parameters(np.random.default_rng(0).uniform(-1, 1, 42))
    lower, upper = preset.workspace.bounds(geometry.home_pose)
    poses = np.random.default_rng(1).uniform(lower, upper, (IK_POSES, 6))
    ik_s, lengths = best_time(lambda: leg_lengths(geometry, poses), repeat=7)
    fk_s, fk = best_time(lambda: forward_kinematics(geometry, lengths[:FK_POSES]), repeat=5)
    pos, ang = pose_errors(fk.poses, poses[:FK_POSES])
    legs_back = leg_lengths(geometry, fk.poses)
    return {
        "machine": machine(),
        "ik": {"poses": IK_POSES, "seconds": ik_s, "target_seconds": 0.1},
        "fk": {
            "poses": FK_POSES,
            "seconds": fk_s,
            "target_seconds": 0.2,
            "converged": int(fk.converged.sum()),
            "max_iterations": int(fk.iterations.max()),
            "max_position_error_mm": float(pos.max()),
            "max_orientation_error_deg": float(np.rad2deg(ang).max()),
            "max_leg_error_mm": float(np.abs(legs_back - lengths[:FK_POSES]).max()),
        },
    }


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    ik, fk = r["ik"], r["fk"]
    return f"""## Kinematics (`subcal bench kinematics`)

Machine: {r["machine"]}; BLAS single-threaded. Paper preset with random U(-1, 1) mm
parameter errors, poses uniform over the full workspace; best of several runs.

| step | poses | wall time | target | max round-trip error |
|---|---:|---:|---:|---|
| IK (vectorised) | {ik["poses"]:,} | {ik["seconds"] * 1e3:.1f} ms | <= {ik["target_seconds"] * 1e3:.0f} ms | - |
| FK (damped Newton, vectorised) | {fk["poses"]:,} | {fk["seconds"] * 1e3:.1f} ms | <= {fk["target_seconds"] * 1e3:.0f} ms | {fk["max_position_error_mm"]:.1e} mm, {fk["max_orientation_error_deg"]:.1e} deg |

FK converged on {fk["converged"]:,} of {fk["poses"]:,} poses in at most {fk["max_iterations"]} iterations;
max leg-length mismatch at the returned poses {fk["max_leg_error_mm"]:.1e} mm.
"""


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run()
    return emit(args, "kinematics", r, markdown(r))
