"""``subcal bench adequacy``: the accuracy claim when the model is wrong (BENCHMARKS.md, "adequacy").

Truths of our own simulator (:mod:`kinematics.simulate_mismatch`, independent of
the estimator's code path), each with the model-form gravity and thermal terms
and one effect the model lacks. Multi-condition truths: the paper geometry, 4
sessions (the conditions protocol, docs/conditions.md) or 6 sessions (two more
conditions), 30 poses each, mid noise with the paper's impulses, calibrated with
``--terms gravity,thermal``; held out 2 x 60 targets at (30, 12) and (60, 18).
Drift: one session of 50 poses at (45, 10) without terms, the tracker drifting
by 0.07, 0.05 or 0.03 mm from the first sample to the last, held out at the same
condition, beside the same machine without drift (white noise). Actuator errors
(:mod:`kinematics.simulate_leg_errors`, on that control machine and session):
backlash 0.03 mm, pitch 0.03 mm at a 5 mm lead, a 0.15 mm quadratic or S-curve (u^3)
over the stroke, 400 ppm on leg 3; the held-out targets commanded in their order on the
machine with the error. Tracker scale: 50 ppm, undeclared and declared
(``tracker_scale_ppm``). Per trial: the held-out
mean command position error on the true machine, ``predicted_position_mm`` /
that, ``model_adequate`` and the tests that fired.

A trial meets the issue's target when predicted / actual is in 0.7-1.5, or the
model is called inadequate with a test of the effect's kind (:data:`KIND_TESTS`).
The large-stroke preset repeats control and statics (6 sessions): a geometry
that is not the paper's.
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import replace

import numpy as np

from benchmarks.common import Progress, emit, machine
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths_at
from kinematics.metrics import pose_errors
from kinematics.simulate import noise_for_level
from kinematics.simulate_leg_errors import ActuatorError, stroke_range, with_leg_error
from kinematics.simulate_mismatch import draw_truth, held_out_errors, simulate_mismatch_campaign

FOUR = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))
SIX = (*FOUR, (30.0, 18.0), (60.0, 8.0))
EIGHT = (*SIX, (80.0, 16.0), (50.0, 14.0))
DRIFT_CONDITION = ((45.0, 10.0),)
TERMS = CalibrationOptions(terms=["gravity", "thermal"])
# the tests that name each truth's kind of effect
KIND_TESTS = {
    "statics": {"leg_load", "height_gravity"},
    "height_gravity": {"height_gravity", "leg_load"},
    "session_gradient": {"session_offsets", "cross_validation"},
    "drift": {"sample_order_trend", "autocorrelation"},
    "plates": set(),
    "tracker_scale": set(),
    "control": set(),
    "backlash": {"backlash"},
    "pitch": {"screw_pitch"},
    "stroke": {"stroke_nonlinearity"},
    "stroke-cubic": {"stroke_nonlinearity"},
    "scale": {"encoder_scale"},
    "warming": {"legs_warming"},
}
# actuator errors (kinematics.simulate_leg_errors) on the control machine, one session: (size, options)
LEG_ERRORS = {
    "backlash": (0.03, {}),
    "pitch": (0.03, {"lead_mm": 5.0}),
    "stroke": (0.15, {}),
    "stroke-cubic": (0.15, {}),  # an S-curve (u^3): what the stroke term's spline part is for
    "scale": (4e-4, {"leg": 2}),
    "warming": (3.0, {}),  # K over the session (and over the held-out sequence: the legs warm as they work)
}
# the other sizes of the same kinds (mm)
MORE_LEG_ERROR_SIZES = (("backlash", 0.02), ("stroke", 0.05))
# pitch errors of 0.03 mm at other leads: 3 mm (on the pitch test's grid) and 7 mm (off it), undeclared and declared
OTHER_LEADS_MM = ((3.0, False), (7.0, False), (7.0, True))
TRUTHS = ("control", "statics", "height_gravity", "session_gradient", "plates", "tracker_scale")
SCALE_PPM = 50.0


def trial(
    kind: str,
    seed: int,
    conditions,
    preset: str = "paper",
    declared_ppm: float = 0.0,
    size: float | None = None,
    options: CalibrationOptions | None = None,
    leg: dict | None = None,
) -> dict:
    """One seeded trial (module docstring); ``size`` of the effect (default per kind); ``options`` instead of the
    case's own (``--terms auto``: :func:`auto_trial`); ``leg``: the actuator error's options instead of the
    kind's (:data:`LEG_ERRORS`)."""
    leg = LEG_ERRORS[kind][1] if leg is None and kind in LEG_ERRORS else leg
    p = PRESETS[preset]
    size = SCALE_PPM * 1e-6 if kind == "tracker_scale" else size
    truth = draw_truth(p.geometry, "control" if kind in LEG_ERRORS else kind, seed, size)
    single = len(conditions) == 1
    c = simulate_mismatch_campaign(
        p.geometry,
        p.workspace,
        noise_for_level("mid"),
        truth,
        conditions,
        n_samples=50 if single else 30,
        held_out_conditions=conditions if single else ((30.0, 12.0), (60.0, 18.0)),
        seed=seed,
    )
    sessions = [replace(s, tracker_scale_ppm=declared_ppm) for s in c.sessions]
    if kind in LEG_ERRORS:
        size = LEG_ERRORS[kind][0] if size is None else size
        sessions = [with_leg_error(sessions[0], kind, size, seed=seed, **leg)]
    options = options or (CalibrationOptions() if single else TERMS)
    r = calibrate(sessions[0] if single else sessions, options)
    if kind in LEG_ERRORS:
        actual = _leg_error_actual(c, r, kind, seed, size, leg)
    else:
        actual = float(held_out_errors(c, r.model, r.condition_terms)[0].mean())
    a = r.accuracy
    fired = [t["name"] for t in a.tests if t["significant"]]
    ratio = a.predicted_position_mm / actual
    named = a.model_adequate is False and bool(set(fired) & KIND_TESTS[kind])
    return {
        "chosen": None if r.term_selection is None else _chosen(r.term_selection, r.layout.stroke_knots),
        "actual_mm": actual,
        "covariance_mm": a.covariance_position_mm,
        "predicted_mm": a.predicted_position_mm,
        "ratio": ratio,
        "adequate": a.model_adequate,
        "fired": fired,
        "cross_validated": a.cross_validation is not None,
        "target_met": bool(0.7 <= ratio <= 1.5 or named),
        "seconds": r.timings_s["total"],
        "accuracy_seconds": r.timings_s["accuracy"],
    }


def _chosen(selection: dict, spline: bool) -> list[str]:
    """The terms ``--terms auto`` chose, ``scale`` among them when it added the scale errors; ``stroke`` as
    ``stroke (spline)`` when the evidence gave it its spline part (``spline``)."""
    chosen = ["stroke (spline)" if t == "stroke" and spline else t for t in selection["chosen"]]
    return [*chosen, *(["scale"] if selection.get("scale_factors_chosen") else [])]


def _leg_error_actual(c, r, kind: str, seed: int, size: float, leg: dict) -> float:
    """Mean held-out command position error (mm) of ``r`` on the true machine with the actuator error ``kind`` of
    ``size``: the targets commanded in their order, each leg physically ``c + e(c)`` at command ``c``."""
    condition, targets = c.held_out_conditions[0], c.held_out_poses[0]
    at = np.tile(condition, (targets.shape[0], 1))
    commands = leg_lengths_at(r.model, targets, r.condition_terms, at)
    if (legs := r.leg_correction()) is not None:  # the targets commanded in order: sequence
        commands = legs.commands(commands, r.model.length_scales)
    kwargs = leg
    # the stroke error curves over the range the calibration's machine had (with_leg_error's), not the targets'
    stroke = stroke_range(r.nominal, c.sessions[0].leg_lengths)
    e = ActuatorError(kind=kind, size=size, seed=seed, **kwargs).error(commands, r.nominal, stroke)
    reached = c.truth.reached(commands + e, at, targets, len(c.sessions))
    return float(pose_errors(reached, targets)[0].mean())


# the one-session rows again with --terms auto
AUTO_KINDS = ("control", "backlash", "pitch", "stroke", "stroke-cubic", "scale")


def auto_trial(kind: str, seed: int) -> dict:
    """One seeded one-session trial of ``kind`` calibrated with ``--terms auto``, beside the plain calibration's
    held-out error on the same data."""
    plain = trial(kind, seed, DRIFT_CONDITION)
    auto = trial(kind, seed, DRIFT_CONDITION, options=CalibrationOptions(terms="auto"))
    return {**auto, "plain_actual_mm": plain["actual_mm"], "auto_over_plain": auto["actual_mm"] / plain["actual_mm"]}


def summarise_auto(kind: str, rows: list[dict]) -> dict:
    """A ``--terms auto`` row: the held-out error against the plain calibration's, the terms chosen."""
    chosen = Counter("+".join(r["chosen"]) or "static" for r in rows)
    return {
        "truth": kind,
        "trials": len(rows),
        "plain_actual_mm": float(np.median([r["plain_actual_mm"] for r in rows])),
        "actual_mm": float(np.median([r["actual_mm"] for r in rows])),
        "auto_over_plain": float(np.median([r["auto_over_plain"] for r in rows])),
        "auto_over_plain_max": float(max(r["auto_over_plain"] for r in rows)),
        "ratio_median": float(np.median([r["ratio"] for r in rows])),
        "target_share": float(np.mean([r["target_met"] for r in rows])),
        "chosen": dict(chosen.most_common()),
        "rows": rows,
    }


def summarise(rows: list[dict]) -> dict:
    """Medians and shares over a case's trials."""
    fired = Counter(name for r in rows for name in r["fired"])
    return {
        "trials": len(rows),
        "actual_mm": float(np.median([r["actual_mm"] for r in rows])),
        "covariance_mm": float(np.median([r["covariance_mm"] for r in rows])),
        "predicted_mm": float(np.median([r["predicted_mm"] for r in rows])),
        "ratio_median": float(np.median([r["ratio"] for r in rows])),
        "ratio_range": [float(min(r["ratio"] for r in rows)), float(max(r["ratio"] for r in rows))],
        "inadequate_share": float(np.mean([r["adequate"] is False for r in rows])),
        "cross_validated_share": float(np.mean([r["cross_validated"] for r in rows])),
        "target_share": float(np.mean([r["target_met"] for r in rows])),
        "fired": dict(fired.most_common()),
        "accuracy_time_share": float(
            np.median([r["accuracy_seconds"] / (r["seconds"] - r["accuracy_seconds"]) for r in rows])
        ),
    }


def cases(trials: int) -> list[tuple]:
    """(label, truth, conditions, preset, declared ppm, effect size, trials, pitch lead mm or None, whether the
    lead is declared) of every case."""
    out = []
    for kind in TRUTHS:
        for label, conditions in (("4 sessions", FOUR), ("6 sessions", SIX)):
            n = 5 * trials if kind == "control" and label == "6 sessions" else trials
            out.append((label, kind, conditions, "paper", 0.0, None, n))
    out.append(("6 sessions, 0.04 mm sag", "statics", SIX, "paper", 0.0, 0.04, trials))
    out.append(("8 sessions", "session_gradient", EIGHT, "paper", 0.0, None, trials))
    out.append(("6 sessions, 50 ppm declared", "tracker_scale", SIX, "paper", SCALE_PPM, None, trials))
    for size in (0.07, 0.05, 0.03):
        out.append((f"1 session, 50 samples, {size:g} mm", "drift", DRIFT_CONDITION, "paper", 0.0, size, 2 * trials))
    out.append(("1 session, 50 samples", "control", DRIFT_CONDITION, "paper", 0.0, None, 2 * trials))
    units = {"warming": "K"}
    for kind, size in [*((k, v[0]) for k, v in LEG_ERRORS.items()), *MORE_LEG_ERROR_SIZES]:
        what = {"scale": f"{size * 1e6:g} ppm on leg {LEG_ERRORS['scale'][1].get('leg', 0) + 1}"}.get(kind)
        what = what or f"{size:g} {units.get(kind, 'mm')}"
        out.append((f"1 session, 50 samples, {what}", kind, DRIFT_CONDITION, "paper", 0.0, size, 2 * trials))
    for lead, declared in OTHER_LEADS_MM:
        label = f"1 session, 50 samples, 0.03 mm at a {lead:g} mm lead" + (", declared" if declared else "")
        out.append((label, "pitch", DRIFT_CONDITION, "paper", 0.0, 0.03, 2 * trials, lead, declared))
    out.append(("6 sessions, large-stroke", "control", SIX, "large-stroke", 0.0, None, trials))
    out.append(("6 sessions, large-stroke", "statics", SIX, "large-stroke", 0.0, None, trials))
    return [(*case, None, False)[:9] for case in out]


def run(trials: int) -> dict:
    """Every case of the section."""
    todo = cases(trials)
    progress = Progress(sum(c[6] for c in todo) + 2 * trials * len(AUTO_KINDS), "adequacy")
    out = []
    for label, kind, conditions, preset, ppm, size, n, lead, declared in todo:
        leg = None if lead is None else {"lead_mm": lead}
        options = CalibrationOptions(pitch_lead_mm=lead) if declared else None
        rows = []
        for seed in range(n):
            rows.append(trial(kind, seed, conditions, preset, ppm, size, options, leg))
            progress.step()
        out.append({"case": label, "truth": kind, **summarise(rows), "rows": rows})
    auto = []
    for kind in AUTO_KINDS:
        rows = []
        for seed in range(2 * trials):
            rows.append(auto_trial(kind, seed))
            progress.step()
        auto.append(summarise_auto(kind, rows))
    progress.close()
    return {"machine": machine(), "trials": trials, "cases": out, "auto": auto, "cost": cost()}


def cost(repeat: int = 3) -> dict:
    """Wall time of the checks beside the rest of the calibration (best of ``repeat``): 6 x 30 with terms, and one
    session of 5,000 samples (the size of ``bench speed``'s largest)."""
    from kinematics.simulate import simulate_campaign

    p = PRESETS["paper"]
    six = simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), draw_truth(p.geometry, "control", 0), SIX
    ).sessions
    large = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=5000, seed=1).session
    out = {}
    for name, data, options in (("6 x 30, terms", six, TERMS), ("1 x 5000", large, CalibrationOptions())):
        runs = [calibrate(data, options).timings_s for _ in range(repeat)]
        best = min(runs, key=lambda t: t["total"])
        out[name] = {"total_s": best["total"], "accuracy_s": best["accuracy"]}
    return out


def _fired(counts: dict, n: int) -> str:
    return ", ".join(f"{name} {count}/{n}" for name, count in counts.items()) or "none"


def _misses(r: dict) -> str:
    """One clause per case whose target is not met in every trial."""
    short = [c for c in r["cases"] if c["target_share"] < 1.0]
    return "; ".join(
        f"{c['truth']} ({c['case']}) meets the target in {100 * c['target_share']:.0f} % "
        f"(called inadequate in {100 * c['inadequate_share']:.0f} %)"
        for c in short
    ) + (
        ". A per-session gradient leaves in the residuals only what the per-leg functions cannot absorb of the "
        "sessions' draws, sometimes almost nothing, while a held-out session draws a new one; more sessions find it. "
        "A tracker's scale error and a drift too small for the trend test are what self-calibration cannot see; "
        "a screw pitch at a lead off the pitch test's grid is found only when the lead is declared"
        if short
        else "none"
    )


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    rows = "".join(
        f"| {c['truth']} | {c['case']} | {c['trials']} | {c['actual_mm']:.4f} | {c['covariance_mm']:.4f} | "
        f"{c['predicted_mm']:.4f} | {c['ratio_median']:.2f} ({c['ratio_range'][0]:.2f}-{c['ratio_range'][1]:.2f}) | "
        f"{100 * c['inadequate_share']:.0f} % | {100 * c['target_share']:.0f} % | {_fired(c['fired'], c['trials'])} |\n"
        for c in r["cases"]
    )
    six = next(c for c in r["cases"] if c["case"] == "6 sessions" and c["truth"] == "control")
    return (
        f"""## Adequacy: the accuracy claim when the model is wrong (`subcal bench adequacy`)

Truths of our own simulator (kinematics/simulate_mismatch.py), each with the model's gravity and thermal terms
and one effect the model lacks; paper geometry unless said, mid noise with impulses, `--terms gravity,thermal`
for the multi-session cases (4 sessions: the conditions protocol; 6: two more conditions), held out 2 x 60
targets at (30, 12) and (60, 18) deg/C; drift and its white-noise twin: one session of 50 poses, no terms.
{r["machine"]}. Medians over the trials (mm: mean command position error); "target met": predicted / actual in
0.7-1.5, or `model_adequate: false` with a test of the effect's kind.

| truth | case | trials | held-out actual | covariance | predicted | predicted / actual (range) | inadequate | target met | tests that fired |
|---|---|---|---|---|---|---|---|---|---|
{rows}
- Control, 6 sessions: `model_adequate` true in {100 * (1 - six["inadequate_share"]):.0f} % of
  {six["trials"]} trials (target >= 95 %), predicted / actual {six["ratio_median"]:.2f} (target 0.8-1.25).
- The checks' cost (cross-validation, tests, the workspace prediction), best of 3 in this run: """
        + "; ".join(
            f"{name}: {c['accuracy_s']:.3f} s beside {c['total_s'] - c['accuracy_s']:.3f} s for the rest "
            f"({c['total_s'] / (c['total_s'] - c['accuracy_s']):.2f}x today's)"
            for name, c in r["cost"].items()
        )
        + f""" (targets 3x and 1.5x); the median over the 6-session control trials: {six["accuracy_time_share"]:.2f}x
  on top.
- Misses, as measured: """
        + _misses(r)
        + """.
- With 4 sessions there is no cross-validation (no redundancy for session effects: reported in the warnings and
  `accuracy.reasons`); a tracker's scale error is invisible to self-calibration and only a declared
  `tracker_scale_ppm` makes the claim hold.
"""
        + _auto_table(r.get("auto", []))
    )


def _auto_table(auto: list[dict]) -> str:
    """The one-session actuator rows again with ``--terms auto`` (the leg terms and the scale errors
    candidates)."""
    if not auto:
        return ""
    rows = "".join(
        f"| {a['truth']} | {a['trials']} | {a['plain_actual_mm']:.4f} | {a['actual_mm']:.4f} | "
        f"{a['auto_over_plain']:.2f} (max {a['auto_over_plain_max']:.2f}) | {a['ratio_median']:.2f} | "
        f"{100 * a['target_share']:.0f} % | {_fired(a['chosen'], a['trials'])} |\n"
        for a in auto
    )
    return f"""
The one-session actuator rows again with `--terms auto` (the leg terms backlash, pitch and stroke and the
scale errors candidates, added to the best condition candidate, here static: one condition; each fitted when
its leg-space test points to it), each trial beside the plain calibration of the same data (held-out mean
command position error, mm, the targets commanded in their order with the model's leg terms when chosen;
"scale": the scale errors chosen; "stroke (spline)": the stroke term with the spline part its evidence asked for):

| truth | trials | held-out, plain | held-out, auto | auto / plain (median, max) | predicted / actual | target met | chosen |
|---|---|---|---|---|---|---|---|
{rows}"""


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(trials=1 if args.quick else max(args.trials // 2, 2))
    return emit(args, "adequacy", r, markdown(r))
