"""``subcal bench heldout``: how often the held-out verdict is wrong (BENCHMARKS.md, "held-out evidence").

A validation's ``evidence`` (:mod:`factors.accuracy.held_out`) says whether held-out samples support the
calibration's predicted accuracy and names the held-out poses that are outliers of their set. Measured on
the paper and large-stroke presets, 50 calibration samples, 30 held-out samples, seeded:

* ``clean``: held-out data as declared; the claim holds, so "not supported" is a false alarm, and so is
  every pose named an outlier.
* ``5 spoiled``: five held-out readings moved 0.5 mm in a random direction (the issue's case); "not
  supported" is right, the five should be named and nothing else, and the other 25 should support it.
* ``noise x2, declared kept``: the tracker's noise is twice the declared and the calibration keeps the
  declared (``estimate_noise`` off), so its prediction is too small: "not supported" is right.
* ``noise x2, learned``: the same data, the noise learned (the default): the claim holds.
* ``mismatch: KIND``: machines the model does not describe (:mod:`kinematics.simulate_mismatch`: a compliant
  platform, a gradient or a drift per session, a tracker scale error), calibrated on one session and validated on
  a second measured the same way; the claim holds in a trial when the realised mean command error over 60
  held-out targets on the true machine is within 2x the predicted accuracy (the verdicts' "fit for use" factor).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from benchmarks.common import emit, machine
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.session import Noise
from kinematics.simulate import noise_for_level, simulate_campaign

PRESET_NAMES = ("paper", "large-stroke")
MID = noise_for_level("mid")
SPOILED, SPOIL_MM = 5, 0.5
SCENARIOS = {
    "clean": {"truth": True},  # truth: the held-out data, as measured, agree with the claim
    "5 spoiled": {"truth": False, "spoiled": SPOILED},
    "noise x2, declared kept": {"truth": False, "factor": 2.0, "estimate_noise": False},
    "noise x2, learned": {"truth": True, "factor": 2.0},
    **{f"mismatch: {kind}": {"kind": kind} for kind in ("statics", "session_gradient", "drift", "tracker_scale")},
}
CLAIM_FACTOR = 2.0  # a mismatch trial's claim holds when the realised error is within this factor of the prediction


def _mismatch_case(preset: str, kind: str, seed: int) -> dict:
    """A machine the model does not describe: calibrated on one session, validated on a second."""
    from app.services.use_cases import validate
    from kinematics.simulate_mismatch import draw_truth, held_out_errors, simulate_mismatch_campaign

    p = PRESETS[preset]
    day = (45.0, 10.0)
    c = simulate_mismatch_campaign(
        p.geometry, p.workspace, MID, draw_truth(p.geometry, kind, seed), (day, day), n_samples=50,
        held_out_conditions=(day,), seed=seed, impulse_probability=0.0,
    )  # fmt: skip
    result = calibrate(c.sessions[0])
    e = validate(result, c.sessions[1]).evidence
    realised = float(held_out_errors(c, result.model, None)[0].mean())
    predicted = result.accuracy.predicted_position_mm
    return {
        "supported": e.supported,
        "without_outliers": e.supported_without_outliers,
        "named_spoiled": 0,
        "named_clean": len(e.outlier_samples),
        "ratio": e.observed_position_mm / e.expected_position_mm,
        "truth": predicted is not None and realised <= CLAIM_FACTOR * predicted,
    }


def _case(task: tuple) -> tuple:
    from app.services.use_cases import validate

    preset, name, seed = task
    spec, p = SCENARIOS[name], PRESETS[preset]
    if "kind" in spec:
        return task, _mismatch_case(preset, spec["kind"], seed)
    factor = spec.get("factor", 1.0)
    true_noise = Noise(MID.position_mm * factor, MID.orientation_deg * factor)
    c = simulate_campaign(p.geometry, p.workspace, true_noise, 50, 30, seed=seed, impulse_probability=0.0)
    session = replace(c.session, noise=MID)  # declared: the mid level, whatever the truth
    held_out = replace(c.validation, noise=MID)
    spoiled = np.zeros(0, int)
    if spec.get("spoiled"):
        rng = np.random.default_rng(seed + 7)
        spoiled = np.sort(rng.choice(held_out.n_samples, spec["spoiled"], replace=False))
        step = rng.normal(size=(spoiled.size, 3))
        poses = held_out.poses.copy()
        poses[spoiled, :3] += SPOIL_MM * step / np.linalg.norm(step, axis=1)[:, None]
        held_out = replace(held_out, poses=poses)
    result = calibrate(session, CalibrationOptions(estimate_noise=spec.get("estimate_noise", True)))
    e = validate(result, held_out).evidence
    named = set(e.outlier_samples)
    return task, {
        "supported": e.supported,
        "without_outliers": e.supported_without_outliers,
        "named_spoiled": len(named & set(spoiled.tolist())),
        "named_clean": len(named - set(spoiled.tolist())),
        "ratio": e.observed_position_mm / e.expected_position_mm,
        "truth": spec["truth"],
    }


def run(trials: int, workers: int | None = None) -> dict:
    """Every preset x scenario x seed (process pool); the cells."""
    tasks = [(preset, name, 900 + k) for preset in PRESET_NAMES for name in SCENARIOS for k in range(trials)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        done = list(pool.map(_case, tasks, chunksize=4))
    cells: dict = {}
    for (preset, name, _), out in done:
        cells.setdefault(preset, {}).setdefault(name, []).append(out)
    return {"machine": machine(), "trials": trials, "cells": cells}


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        f"`subcal bench heldout --trials {r['trials']}` on {r['machine']}: {r['trials']} seeded trials per preset and "
        "scenario (50 calibration, 30 held-out samples; benchmarks/held_out_bench.py says how each truth is known). "
        '*Truth*: whether the held-out data, as measured, agree with the claim; *wrong* counts "not supported" where '
        'they agree and "supported" where they do not.',
        "",
        "| preset | scenario | truth | said not supported | wrong | poses named: spoiled / clean | others support it "
        "| observed / expected (median) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for preset, cells in r["cells"].items():
        for name, outs in cells.items():
            agree = sum(o["truth"] for o in outs)
            truth = "agree" if agree == len(outs) else "disagree" if agree == 0 else f"agree in {agree}/{len(outs)}"
            said_not = sum(o["supported"] is False for o in outs)
            wrong = sum((o["supported"] is False) == o["truth"] for o in outs)
            spoiled = sum(o["named_spoiled"] for o in outs)
            clean = sum(o["named_clean"] for o in outs)
            n_spoiled = SCENARIOS[name].get("spoiled", 0) * len(outs)
            others = [o["without_outliers"] for o in outs if o["without_outliers"] is not None]
            others_text = f"{sum(others)}/{len(others)}" if others else "-"
            ratio = float(np.median([o["ratio"] for o in outs]))
            lines.append(
                f"| {preset} | {name} | {truth} | {said_not}/{len(outs)} | {wrong}/{len(outs)} "
                f"| {spoiled}/{n_spoiled} / {clean} | {others_text} | {ratio:.2f} |"
            )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(trials=3 if args.quick else args.trials, workers=args.workers)
    return emit(args, "heldout", r, markdown(r))
