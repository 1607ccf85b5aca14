"""``subcal bench actuators``: live campaigns on machines whose actuators err (BENCHMARKS.md, "actuators").

Each trial closes a campaign's loop with the simulator (:func:`factors.live.simulation.run_simulated_campaign`:
the paper geometry, true parameters U(-1, 1) mm, mid noise declared and true, no impulses, batch 4, target
0.02 mm) on a machine with one actuator error of :mod:`kinematics.simulate_leg_errors` (a play in each leg's nut,
a screw-pitch error, a stroke nonlinearity, one leg's encoder scale, legs warming), applied to all the
campaign's commands in the order sent; the campaign stops by its own verdict and its samples are calibrated by the
batch pipeline. Realised: the mean command position error of the finished model over 500 held-out workspace
poses commanded in order on the true machine, its actuators included. A campaign's word is right when it stops
with the realised error within 1.25x the target, or says that the target needs a term the model lacks.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from benchmarks.common import emit, machine
from factors.accuracy.leg_space_tests import LEG_EFFECTS
from factors.live.campaign import MODEL_LACKS, REACHED, CampaignPlan
from factors.live.simulation import commanded, run_simulated_campaign
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.metrics import pose_errors
from kinematics.simulate import noise_for_level, workspace_poses
from kinematics.simulate_leg_errors import ActuatorError

TARGET_MM = 0.02
SLACK = 1.25  # the campaign's own promise: within 1.25x the target (docs/live-campaign.md)
MAX_POSES = 200
# the leg-space test whose effect names each kind (factors/accuracy/leg_space_tests.py)
NAMED_BY = {
    "backlash": "backlash",
    "pitch": "screw_pitch",
    "stroke": "stroke_nonlinearity",
    "scale": "encoder_scale",
    "warming": "legs_warming",
}
# (label, actuator errors): the sizes of issue 30's table
ROWS = (
    ("control", ()),
    ("backlash 0.02 mm", (ActuatorError(kind="backlash", size=0.02),)),
    ("backlash 0.03 mm", (ActuatorError(kind="backlash", size=0.03),)),
    ("pitch 0.03 mm, 5 mm lead", (ActuatorError(kind="pitch", size=0.03),)),
    ("stroke 0.15 mm", (ActuatorError(kind="stroke", size=0.15),)),
    ("scale 400 ppm, leg 1", (ActuatorError(kind="scale", size=4e-4),)),
    ("legs warming 3 K over 100 commands", (ActuatorError(kind="warming", size=3.0, over_commands=100),)),
)


def realised(model, truth, errors, nominal) -> float:
    """Mean command position error (mm) of ``model`` over 500 held-out workspace poses sent in order to ``truth``
    with its actuator ``errors``."""
    targets = workspace_poses(nominal, 500, seed=99)
    _, reached = commanded(model, truth, targets, actuators=errors)
    return float(pose_errors(reached, targets)[0].mean())


def trial(row: int, seed: int) -> dict:
    """One campaign on the row's machine, and its batch calibration."""
    errors = ROWS[row][1]
    nominal = PRESETS["paper"].geometry
    errors = tuple(replace(e, seed=seed) for e in errors)
    run = run_simulated_campaign(
        CampaignPlan(target_position_mm=TARGET_MM, max_poses=MAX_POSES, batch=4),
        nominal,
        noise_for_level("mid"),
        seed=seed,
        actuators=errors,
    )
    result = calibrate(run.session)
    last = run.steps[-1]
    named = bool(errors) and LEG_EFFECTS[NAMED_BY[errors[0].kind]] in last.reason
    return {
        "poses": run.session.n_samples,
        "ended": last.reason.split(":")[0].split(" (")[0],
        "named": named,
        "realised_mm": realised(result.model, run.truth, errors, nominal),
        "predicted_mm": last.predicted_position_mm,
        "batch_predicted_mm": result.accuracy.predicted_position_mm,
        "batch_adequate": result.accuracy.model_adequate,
    }


def run(trials: int, workers: int) -> dict:
    """Every row with ``trials`` seeds."""
    cells = [(k, s) for k in range(len(ROWS)) for s in range(trials)]
    with ProcessPoolExecutor(workers) as pool:
        out = list(pool.map(trial, *zip(*cells, strict=True)))
    rows = [{"label": label, "trials": out[k * trials : (k + 1) * trials]} for k, (label, _) in enumerate(ROWS)]
    return {"machine": machine(), "trials": trials, "rows": rows}


def _row(row: dict) -> str:
    t = row["trials"]
    n = len(t)
    ratio = np.array([x["realised_mm"] for x in t]) / TARGET_MM
    ends = {word: sum(x["ended"] == word for x in t) for word in (REACHED, MODEL_LACKS)}
    other = n - sum(ends.values())
    right = sum(
        (x["ended"] == MODEL_LACKS) or (x["ended"] == REACHED and r <= SLACK) for x, r in zip(t, ratio, strict=True)
    )
    inadequate = sum(x["batch_adequate"] is False for x in t)
    return (
        f"| {row['label']} | {n} | {int(np.median([x['poses'] for x in t]))} | {ends[REACHED]} | "
        f"{ends[MODEL_LACKS]} ({sum(x['named'] for x in t)}) | {other} | {np.median(ratio):.2f} ({ratio.max():.2f}) | "
        f"{sum(x['ended'] == REACHED and r > SLACK for x, r in zip(t, ratio, strict=True))} | "
        f"{100 * right / n:.0f} % | {inadequate} |\n"
    )


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    return f"""## Actuators that err: live campaigns on them (`subcal bench actuators`)

{r["trials"]} seeded campaigns per row (benchmarks/actuator_bench.py): paper geometry, true parameters U(-1, 1) mm,
mid noise declared and true, no impulses, batch 4, target {TARGET_MM:g} mm, max_poses {MAX_POSES}; one actuator
error of the simulator on all commands in the order sent. Realised: the finished model's mean command position
error over 500 held-out poses sent in order to the true machine. Right: stopped within {SLACK:g}x the target, or
said the target needs a term the model lacks (target: >= 90 %; control: that word is a false alarm). {r["machine"]}.

| machine | trials | poses (median) | "target reached" | "needs a term the model lacks" (naming the machine's effect) | other ends | realised / target: median (max) | reached but beyond {SLACK:g}x | right | batch `model_adequate: false` |
|---|---|---|---|---|---|---|---|---|---|
""" + "".join(_row(row) for row in r["rows"])


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(1 if args.quick else max(args.trials // 2, 2), args.workers or 2)
    return emit(args, "actuators", r, markdown(r))
