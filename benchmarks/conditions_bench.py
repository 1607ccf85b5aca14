"""``subcal bench conditions``: condition terms and multi-session calibration (BENCHMARKS.md, "conditions").

The issue's protocol (docs/conditions.md): the paper geometry with U(-1, 1) mm
errors, gravity a_i, b_i ~ U(-0.1, 0.1) mm, alpha_i = 1.2e-5 /K +- 10 %; four
sessions of 30 poses at (20, 15), (45, 5), (70, 20), (88, 10) (deg, C), mid
noise with the paper's impulses; held out 30 poses at each of (30, 12) and
(60, 18). Per seeded trial:

* subcal with both terms, and the best static 42-parameter model (subcal on all
  four sessions);
* a plain scipy fit of the same model: ``least_squares(loss="huber",
  f_scale=1.345, x_scale="jac")`` on the whitened leg residuals with the
  analytic Jacobian (the same, finite-difference-checked functions), from the
  nominal and the steel expansion, with and without the terms;
* mean command position error at the held-out conditions, and at the
  calibrated conditions (60 workspace poses at each);
* predicted (covariance) against actual RMS command error at the held-out conditions;
* the truth without condition terms: share of trials reporting each term
  supported, and the accuracy cost of asking for them;
* wall time of 4 x 30 samples with both terms (covariance and tests included)
  beside the scipy fit, in the same run;
* then the physics rows (:mod:`benchmarks.conditions_physics`): statics and
  plate-expansion truths, the ``gravity-statics`` and ``thermal-plates`` terms
  and ``--terms auto``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

import benchmarks.conditions_physics as physics
from benchmarks.common import Progress, emit, machine
from factors.options import CalibrationOptions
from factors.problem.core import State
from factors.solve.pipeline import build_problem, calibrate
from kinematics.campaign import combine_sessions
from kinematics.conditions import ConditionTerms
from kinematics.geometry import PRESETS
from kinematics.metrics import commanded_pose_errors_at
from kinematics.simulate import latin_hypercube_poses, noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign

PAPER = PRESETS["paper"]
PROTOCOL = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))
BOTH = CalibrationOptions(terms=["gravity", "thermal"])


def scipy_fit(sessions, terms: tuple[str, ...]):
    """(model geometry, condition terms or None, seconds) of the plain scipy fit (module docstring)."""
    t0 = time.perf_counter()
    options = CalibrationOptions(terms=list(terms), prior_sigma_mm=None)
    problem = build_problem(combine_sessions(sessions), options)
    x0 = problem.initial_state().theta

    def fun(x):
        return problem.whitened(State(x)).reshape(-1)

    def jac(x):
        from factors.problem.normal_equations import dense_jacobian

        ev = problem.evaluate(State(x))
        return dense_jacobian(problem.W, ev.G, None).reshape(-1, x.size)

    out = least_squares(fun, x0, jac=jac, loss="huber", f_scale=1.345, x_scale="jac", max_nfev=200)
    seconds = time.perf_counter() - t0
    layout = problem.layout
    model = problem.nominal.with_parameters(layout.static_part(out.x))
    if not terms:
        return model, None, seconds
    blocks = layout.blocks(out.x)
    gravity = blocks[:, [layout.column("ga"), layout.column("gb")]] if layout.gravity else None
    thermal = blocks[:, layout.column("ta")] if layout.thermal else None
    return model, ConditionTerms(problem.reference, gravity, thermal), seconds


def _held_out(model, terms, c) -> np.ndarray:
    return np.concatenate(
        [
            commanded_pose_errors_at(model, terms, c.truth, c.true_terms, poses, s.conditions)[0]
            for s, poses in zip(c.held_out, c.held_out_poses, strict=True)
        ]
    )


def trial(seed: int) -> dict:
    """One seeded trial with both true terms."""
    c = simulate_conditions_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), PROTOCOL, seed=seed)
    t0 = time.perf_counter()
    with_terms = calibrate(c.sessions, BOTH)
    seconds = time.perf_counter() - t0
    static = calibrate(c.sessions)
    held = _held_out(with_terms.model, with_terms.condition_terms, c)
    poses = latin_hypercube_poses(PAPER.workspace, PAPER.geometry.home_pose, 60, 1.0, np.random.default_rng(seed))
    at_cal = np.concatenate(
        [
            commanded_pose_errors_at(
                with_terms.model, with_terms.condition_terms, c.truth, c.true_terms, poses, np.array(k)
            )[0]
            for k in PROTOCOL
        ]
    )
    predicted = np.concatenate(
        [
            with_terms.predicted_squared_errors_at(p, s.conditions)[0]
            for s, p in zip(c.held_out, c.held_out_poses, strict=True)
        ]
    )
    sp_model, sp_terms, sp_seconds = scipy_fit(c.sessions, ("gravity", "thermal"))
    sp_static, _, _ = scipy_fit(c.sessions, ())
    return {
        "held_out_mm": float(held.mean()),
        "calibrated_conditions_mm": float(at_cal.mean()),
        "static_held_out_mm": float(_held_out(static.model, None, c).mean()),
        "predicted_rms_mm": float(np.sqrt(predicted.mean())),
        "actual_rms_mm": float(np.sqrt(np.mean(held**2))),
        "scipy_held_out_mm": float(_held_out(sp_model, sp_terms, c).mean()),
        "scipy_static_held_out_mm": float(_held_out(sp_static, None, c).mean()),
        "seconds": seconds,
        "scipy_seconds": sp_seconds,
        "supported": [t.supported for t in with_terms.conditions.tests],
        "auto_cost": physics.auto_cost(c.sessions)[0],
    }


def null_trial(seed: int) -> dict:
    """One seeded trial of a machine without condition terms, asked for both."""
    c = simulate_conditions_campaign(
        PAPER.geometry, PAPER.workspace, noise_for_level("mid"), PROTOCOL, seed=seed, terms=()
    )
    asked, static = calibrate(c.sessions, BOTH), calibrate(c.sessions)
    kept = calibrate(c.sessions, BOTH.model_copy(update={"drop_unsupported_terms": False}))
    base = _held_out(static.model, None, c).mean()
    return {
        "supported": [t.supported for t in asked.conditions.tests],
        "cost": float(_held_out(asked.model, asked.condition_terms, c).mean() / base),
        "cost_kept": float(_held_out(kept.model, kept.condition_terms, c).mean() / base),
    }


TRACKER = np.array([1500.0, 0.0, 300.0, 0.1, 0.0, 0.2])  # base_T_tracker, mm and rad
TARGET = np.array([5.0, 2.0, 30.0, 0.0, 0.0, 0.2])  # platform_T_target


def _seen_from(session, X: np.ndarray):
    """The session as a tracker at ``X`` (4x4) sees a target at TARGET."""
    from dataclasses import replace

    from kinematics.transforms import invert, matrix_pose, pose_matrix

    M = invert(X) @ pose_matrix(session.poses) @ pose_matrix(TARGET)
    return replace(session, poses=matrix_pose(M), frame="tracker")


def tracker_trial(seed: int) -> dict:
    """Tracker frame: the tracker kept in place (one registration) against re-placed for every session.

    Command error of held-out targets at the held-out conditions, reached by the true machine, with
    targets and errors in the frame of the first session's tracker (gauge-free) and commanded through
    that session's registration: what the model does at new conditions. (Re-registering the tracker on
    the held-out session itself would let the registration absorb the conditions, as it does in
    calibration, and flatter a model without terms.)
    """
    from kinematics.forward import forward_kinematics
    from kinematics.inverse import leg_lengths_at
    from kinematics.metrics import pose_errors
    from kinematics.transforms import invert, matrix_pose, pose_matrix

    c = simulate_conditions_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), PROTOCOL, seed=seed)
    X = pose_matrix(TRACKER)
    moved = [pose_matrix(TRACKER + np.r_[0.0, 100.0 * k, 0.0, 0.0, 0.0, 0.2 * k]) for k in range(len(PROTOCOL))]
    Y = pose_matrix(TARGET)
    out = {}
    for name, frames, options in (
        ("in place, both terms", [X] * 4, BOTH.model_copy(update={"share_base_T_tracker": True})),
        ("re-placed per session, both terms asked", moved, BOTH),
        ("in place, static", [X] * 4, CalibrationOptions(share_base_T_tracker=True)),
    ):
        r = calibrate([_seen_from(s, f) for s, f in zip(c.sessions, frames, strict=True)], options)
        errors = []
        reg, X_held = r.registration, frames[0]
        for held, poses in zip(c.held_out, c.held_out_poses, strict=True):
            M_target = invert(X_held) @ pose_matrix(poses) @ Y  # the targets as the tracker sees them
            commanded = matrix_pose(reg.base_T_tracker @ M_target @ invert(reg.platform_T_target))
            legs = leg_lengths_at(r.model, commanded, r.condition_terms, held.conditions)
            static = c.true_terms.static_from_commands(c.truth, legs, held.conditions)
            reached = forward_kinematics(c.truth, static, initial=poses).poses
            errors.append(pose_errors(matrix_pose(invert(X_held) @ pose_matrix(reached) @ Y), matrix_pose(M_target))[0])
        lr = {t.term: t.lr_statistic for t in r.conditions.tests} if r.conditions else {}
        out[name] = {"held_out_mm": float(np.concatenate(errors).mean()), "kept": list(r.layout.terms), **lr}
    return out


def run(trials: int) -> dict:
    """Every number of the section."""
    rows = [trial(seed) for seed in range(trials)]
    nulls = [null_trial(1000 + seed) for seed in range(trials)]
    trackers = [tracker_trial(2000 + seed) for seed in range(max(2, trials // 4))]

    def mean(key, source=rows):
        return float(np.mean([r[key] for r in source]))

    return {
        "machine": machine(),
        "trials": trials,
        "rows": rows,
        "nulls": nulls,
        "held_out_mm": mean("held_out_mm"),
        "calibrated_conditions_mm": mean("calibrated_conditions_mm"),
        "static_held_out_mm": mean("static_held_out_mm"),
        "scipy_held_out_mm": mean("scipy_held_out_mm"),
        "scipy_static_held_out_mm": mean("scipy_static_held_out_mm"),
        "held_over_calibrated": float(np.mean([r["held_out_mm"] / r["calibrated_conditions_mm"] for r in rows])),
        "static_over_held": float(np.min([r["static_held_out_mm"] / r["held_out_mm"] for r in rows])),
        "predicted_over_actual": float(
            np.sqrt(
                np.mean([r["predicted_rms_mm"] ** 2 for r in rows]) / np.mean([r["actual_rms_mm"] ** 2 for r in rows])
            )
        ),
        "seconds_median": float(np.median([r["seconds"] for r in rows])),
        "seconds_max": float(np.max([r["seconds"] for r in rows])),
        "scipy_seconds_median": float(np.median([r["scipy_seconds"] for r in rows])),
        "auto_cost": physics.cost_summary([r["auto_cost"] for r in rows]),
        "null_supported_share": np.mean([n["supported"] for n in nulls], axis=0).tolist(),
        "null_cost": mean("cost", nulls),
        "null_cost_kept": mean("cost_kept", nulls),
        "tracker": {
            name: {
                "held_out_mm": float(np.mean([t[name]["held_out_mm"] for t in trackers])),
                "gravity_lr": float(np.mean([t[name].get("gravity", np.nan) for t in trackers])),
                "thermal_lr": float(np.mean([t[name].get("thermal", np.nan) for t in trackers])),
                "kept_share": float(np.mean([len(t[name]["kept"]) == 2 for t in trackers])),
            }
            for name in trackers[0]
        },
        "tracker_trials": len(trackers),
    }


def _lr(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.0f}"


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    return f"""## Conditions: elevation and temperature terms, four sessions (`subcal bench conditions`)

{r["trials"]} seeded trials of the protocol of docs/conditions.md (paper geometry, 4 sessions x 30 poses at
(20, 15), (45, 5), (70, 20), (88, 10) deg/C, mid noise with impulses, held out 2 x 30 poses at (30, 12) and
(60, 18)); {r["machine"]}. Mean command position error on the true machine (mm):

| model | held-out conditions | calibrated conditions |
|---|---|---|
| subcal, gravity + thermal | {r["held_out_mm"]:.4f} | {r["calibrated_conditions_mm"]:.4f} |
| subcal, static 42 parameters (all four sessions) | {r["static_held_out_mm"]:.4f} | |
| scipy least_squares (Huber), gravity + thermal | {r["scipy_held_out_mm"]:.4f} | |
| scipy least_squares (Huber), static | {r["scipy_static_held_out_mm"]:.4f} | |

- held-out / calibrated conditions: {r["held_over_calibrated"]:.2f} (target <= 1.3);
  static / with terms at the held-out conditions, worst trial: {r["static_over_held"]:.1f}x (target >= 3).
- predicted / actual RMS command error at the held-out conditions: {r["predicted_over_actual"]:.2f}
  (target 0.8-1.25).
- truth without condition terms, both asked for: reported supported in
  {100 * r["null_supported_share"][0]:.0f} % (gravity) and {100 * r["null_supported_share"][1]:.0f} % (thermal)
  of trials (target <= 10 %); accuracy cost {100 * (r["null_cost"] - 1):+.1f} % with the unsupported terms
  dropped (the default; target <= 10 %), {100 * (r["null_cost_kept"] - 1):+.1f} % with every requested term kept
  (`drop_unsupported_terms: false`: 18 more parameters).
- time for 4 x 30 samples with both terms, covariance and tests included: median {r["seconds_median"]:.3f} s,
  max {r["seconds_max"]:.3f} s (target <= 0.2 s); the scipy fit of the same model in the same run, median
  {r["scipy_seconds_median"]:.3f} s (no covariance, no tests).
- `--terms auto` on the same data (the four sessions cannot cross-validate the sets with both terms: chosen by
  the likelihood-ratio tests from the largest set): CPU time against the plain calibration it ends with, median
  {r["auto_cost"]["median"]:.1f}x, largest {r["auto_cost"]["max"]:.1f}x (target <= {physics.AUTO_COST_TARGET:g}x);
  the same choice as cold-started candidates in {100 * r["auto_cost"]["same_choice"]:.0f} % of trials.

Tracker frame ({r["tracker_trials"]} trials, the same protocol seen by a tracker 1.5 m away): mean command
position error of held-out targets given in the tracker frame at the held-out conditions, on the true machine
(mm; targets in the first session's tracker frame, commanded through its registration), and the terms'
likelihood ratios (docs/conditions.md, "keep the tracker in place"):

| tracker | held-out (mm) | gravity LR | thermal LR | both terms kept |
|---|---|---|---|---|
""" + "".join(
        f"| {name} | {v['held_out_mm']:.4f} | {_lr(v['gravity_lr'])} | {_lr(v['thermal_lr'])} | "
        f"{100 * v['kept_share']:.0f} % |\n"
        for name, v in r["tracker"].items()
    )


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked (the physics rows of
    :mod:`benchmarks.conditions_physics` after the protocol's)."""
    r = run(trials=2 if args.quick else args.trials)
    n = 1 if args.quick else args.trials
    rows = physics.QUICK_ROWS if args.quick else physics.ROWS
    progress = Progress(n * len(rows), "conditions, physics rows")
    r["physics"] = physics.run(n, args.quick, lambda *_: progress.step())
    progress.close()
    return emit(args, "conditions", r, markdown(r) + physics.markdown(r["physics"]))
