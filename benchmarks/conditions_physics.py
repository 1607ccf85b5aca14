"""``subcal bench conditions``, physics rows: statics and plate-expansion truths (BENCHMARKS.md, "conditions").

Truths of our own simulator (:mod:`kinematics.simulate_mismatch`: the leg forces of the payload at the true
pose and geometry times each leg's compliance, the rings scaled exactly; independent of the estimator's
linear features), each with the model-form gravity and thermal terms. Six sessions of 30 poses at
:data:`benchmarks.adequacy.SIX`, mid noise with the paper's impulses; held out 2 x 60 targets at (30, 12)
and (60, 18), and 60 at the calibrated condition (45, 5). Rows:

* ``statics``: centre of mass 300 mm above the platform, sag at home at 90 deg of 0.1 or 0.2 mm; calibrated
  with today's terms (gravity, thermal), with ``gravity-statics`` and by ``--terms auto``;
* ``plates``: both rings expand at 23 ppm/K (aluminium), the legs at 12 ppm/K +- 10 % (steel); calibrated
  with today's terms, with ``thermal-plates`` (materials undeclared: steel priors; and declared: steel legs,
  aluminium rings) and by ``--terms auto``;
* ``control``: today's form only; ``--terms auto`` should keep today's terms.

Both presets (the large-stroke geometry is not the paper's).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.adequacy import SIX
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from factors.terms.selection import choose_terms
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level
from kinematics.simulate_mismatch import draw_truth, held_out_errors, simulate_mismatch_campaign

HELD_OUT = ((30.0, 12.0), (60.0, 18.0))
CALIBRATED = (45.0, 5.0)  # one of SIX
TODAY = CalibrationOptions(terms=["gravity", "thermal"])
STATICS = CalibrationOptions(terms=["gravity-statics", "thermal"])
PLATES = CalibrationOptions(terms=["gravity", "thermal-plates"])
DECLARED = CalibrationOptions(
    terms=["gravity", "thermal-plates"], materials={"legs": "steel", "base": "aluminium", "platform": "aluminium"}
)
AUTO = CalibrationOptions(terms="auto")
AUTO_COST_TARGET = 5.0  # --terms auto at most this many plain calibrations (issue 32)
ROWS = (
    ("statics", "paper", 0.1),
    ("statics", "paper", 0.2),
    ("statics", "large-stroke", 0.1),
    ("plates", "paper", None),
    ("plates", "large-stroke", None),
    ("control", "paper", None),
    ("control", "large-stroke", None),
)
QUICK_ROWS = (ROWS[0], ROWS[3], ROWS[5])


def _errors(c, r) -> tuple[float, float, float]:
    """(held-out mean, calibrated-condition mean, held-out RMS) command position error (mm) of result r."""
    e = held_out_errors(c, r.model, r.condition_terms)[0].reshape(len(c.held_out_conditions), -1)
    held = e[: len(HELD_OUT)]
    return float(held.mean()), float(e[len(HELD_OUT) :].mean()), float(np.sqrt(np.mean(held**2)))


def _predicted_rms(c, r) -> float:
    """RMS predicted command position error (mm) at the held-out conditions, from the covariance."""
    pairs = zip(c.held_out_poses[: len(HELD_OUT)], c.held_out_conditions[: len(HELD_OUT)], strict=True)
    return float(np.sqrt(np.mean([r.predicted_squared_errors_at(q, h)[0].mean() for q, h in pairs])))


def _expansion(r, truth) -> dict:
    """Reported expansion coefficients against the truth's: relative errors (1: 100 %)."""
    terms = r.condition_terms
    alpha = np.abs(terms.thermal / truth.terms.thermal - 1)
    out = {"alpha_mean_error": float(abs(terms.thermal.mean() / truth.terms.thermal.mean() - 1))}
    out["alpha_max_leg_error"] = float(alpha.max())
    if terms.plates is not None:
        out["beta_max_error"] = float(np.abs(terms.plates / truth.size - 1).max())
    return out


def auto_cost(sessions) -> tuple[dict, object]:
    """``--terms auto`` against the plain calibration its result is (the chosen terms; when the candidates could
    not be compared, the largest set with unsupported terms dropped), CPU seconds one after the other in this
    process, and whether cold-started candidates (every one from the nominal) choose the same; and the result."""
    start = time.process_time()
    auto = calibrate(sessions, AUTO)
    seconds = time.process_time() - start
    rows = [r for r in auto.term_selection["candidates"] if r["identifiable"]]
    scored = all(r["cross_validated"] for r in rows)
    largest = max((r["terms"] for r in rows), key=len)
    terms = auto.term_selection["chosen"] if scored else [t for t in largest if t != "scale"]
    scale = auto.term_selection["scale_factors_chosen"] if scored else "scale" in largest
    start = time.process_time()
    lead = auto.options.pitch_lead_mm  # the pitch term's lead auto found, when it tried it
    plain_options = CalibrationOptions(
        terms=terms, scale_factors=scale, drop_unsupported_terms=not scored, pitch_lead_mm=lead
    )
    calibrate(sessions, plain_options)
    plain = time.process_time() - start
    cold = choose_terms(sessions, AUTO, calibrate, warm=False)
    same = (cold.layout.model_terms, cold.layout.scale_factors) == (auto.layout.model_terms, auto.layout.scale_factors)
    return {"ratio": seconds / plain, "same_choice": same}, auto


def cost_summary(costs: list[dict]) -> dict:
    """Median and largest auto / plain ratio, the share within 5x and the share choosing as cold candidates."""
    ratios = [c["ratio"] for c in costs]
    return {
        "median": float(np.median(ratios)),
        "max": float(np.max(ratios)),
        "within_5x": _share(costs, lambda c: c["ratio"] <= AUTO_COST_TARGET),
        "same_choice": _share(costs, lambda c: c["same_choice"]),
        "trials": len(costs),
    }


def trial(kind: str, preset: str, size: float | None, seed: int) -> dict:
    """One seeded trial of a row (module docstring)."""
    p = PRESETS[preset]
    truth = draw_truth(p.geometry, kind, seed, size)
    held_out = (*HELD_OUT, CALIBRATED)
    noise = noise_for_level("mid")
    c = simulate_mismatch_campaign(p.geometry, p.workspace, noise, truth, SIX, held_out_conditions=held_out, seed=seed)
    out: dict = {}
    fits = {"today": TODAY, "auto": AUTO}
    if kind == "statics":
        fits["statics"] = STATICS
    if kind == "plates":
        fits |= {"plates": PLATES, "declared": DECLARED}
    out["cost"], auto = auto_cost(c.sessions)
    for name, options in fits.items():
        r = auto if name == "auto" else calibrate(c.sessions, options)
        held, calibrated, rms = _errors(c, r)
        predicted = _predicted_rms(c, r)
        row = {"held_out_mm": held, "calibrated_mm": calibrated, "predicted_over_actual": predicted / rms}
        row |= {"predicted_rms_mm": predicted, "actual_rms_mm": rms}
        row["terms"] = list(r.layout.terms)
        if kind == "plates" or (kind == "control" and name == "today"):
            row |= _expansion(r, truth)
        out[name] = row
    return out


def _span(values: list[float]) -> list[float]:
    """[min, max] of the trials' values."""
    return [float(min(values)), float(max(values))]


def _share(rows: list[dict], test) -> float:
    return float(np.mean([bool(test(r)) for r in rows]))


def summarise(kind: str, preset: str, size: float | None, rows: list[dict]) -> dict:
    """The row's figures over its trials."""

    def mean(fit: str, key: str) -> float:
        return float(np.mean([r[fit][key] for r in rows]))

    def ratio(fit: str, other: str) -> float:
        return float(np.mean([r[fit]["held_out_mm"] / r[other]["held_out_mm"] for r in rows]))

    out = {"kind": kind, "preset": preset, "size": size, "trials": len(rows)}
    out["today_held_out_mm"] = mean("today", "held_out_mm")
    out["auto_held_out_mm"] = mean("auto", "held_out_mm")
    out["auto_terms"] = sorted({"+".join(r["auto"]["terms"]) for r in rows})
    out["auto_cost"] = cost_summary([r["cost"] for r in rows])
    if kind == "statics":
        out |= {
            "statics_held_out_mm": mean("statics", "held_out_mm"),
            "statics_calibrated_mm": mean("statics", "calibrated_mm"),
            "held_over_calibrated": float(
                np.mean([r["statics"]["held_out_mm"] / r["statics"]["calibrated_mm"] for r in rows])
            ),
            "statics_over_today": ratio("statics", "today"),
            "predicted_over_actual": _span([r["statics"]["predicted_over_actual"] for r in rows]),
            "predicted_over_actual_pooled": float(
                np.sqrt(
                    np.mean([r["statics"]["predicted_rms_mm"] ** 2 for r in rows])
                    / np.mean([r["statics"]["actual_rms_mm"] ** 2 for r in rows])
                )
            ),
            "selected_share": _share(rows, lambda r: "gravity-statics" in r["auto"]["terms"]),
        }
    if kind == "plates":
        for fit in ("today", "plates", "declared"):
            out[f"{fit}_alpha_mean_error"] = mean(fit, "alpha_mean_error")
            out[f"{fit}_alpha_max_leg_error"] = float(max(r[fit]["alpha_max_leg_error"] for r in rows))
        for fit in ("plates", "declared"):
            out[f"{fit}_beta_max_error"] = float(max(r[fit]["beta_max_error"] for r in rows))
            out[f"{fit}_within_20"] = _share(
                rows, lambda r, f=fit: r[f]["alpha_mean_error"] <= 0.2 and r[f]["beta_max_error"] <= 0.2
            )
            out[f"{fit}_over_today"] = ratio(fit, "today")
        out["selected_share"] = _share(rows, lambda r: "thermal-plates" in r["auto"]["terms"])
    if kind == "control":
        out["false_selection_share"] = _share(
            rows, lambda r: {"gravity-statics", "thermal-plates"} & set(r["auto"]["terms"])
        )
        out["auto_over_today"] = ratio("auto", "today")
    return out


def run(trials: int, quick: bool = False, on_trial=None) -> list[dict]:
    """Every row's summary over ``trials`` seeded trials (seeds 3000 + k)."""
    out = []
    for kind, preset, size in QUICK_ROWS if quick else ROWS:
        rows = []
        for k in range(trials):
            rows.append(trial(kind, preset, size, 3000 + k))
            if on_trial is not None:
                on_trial(kind, preset, k)
        out.append(summarise(kind, preset, size, rows))
    return out


def markdown(rows: list[dict]) -> str:
    """The physics part of the BENCHMARKS.md "conditions" section."""
    statics = [r for r in rows if r["kind"] == "statics"]
    plates = [r for r in rows if r["kind"] == "plates"]
    control = [r for r in rows if r["kind"] == "control"]
    n = rows[0]["trials"]
    text = f"""
### Physics the per-leg curves lack: statics and plate expansion

{n} seeded trials per row, six sessions of 30 poses (the adequacy set-up), mid noise with impulses, held out
2 x 60 targets at (30, 12) and (60, 18) and 60 at the calibrated (45, 5); truths of our own simulator
(`benchmarks/conditions_physics.py`). Mean command position error on the true machine (mm).

Statics (centre of mass 300 mm above the platform; sag at home at 90 deg):

| preset | sag (mm) | today's terms | gravity-statics | held-out / calibrated | statics / today | predicted / actual: pooled (trials) | statics chosen by auto |
|---|---|---|---|---|---|---|---|
"""
    for r in statics:
        lo, hi = r["predicted_over_actual"]
        text += (
            f"| {r['preset']} | {r['size']:g} | {r['today_held_out_mm']:.4f} | {r['statics_held_out_mm']:.4f} | "
            f"{r['held_over_calibrated']:.2f} | {r['statics_over_today']:.2f} | "
            f"{r['predicted_over_actual_pooled']:.2f} ({lo:.2f}-{hi:.2f}) | {100 * r['selected_share']:.0f} % |\n"
        )
    text += """
Targets: held-out / calibrated <= 1.2; statics / today <= 0.7 at 0.1 mm and <= 0.5 at 0.2 mm; predicted /
actual 0.8-1.25 (pooled: the RMS prediction over all trials against the RMS error, as the protocol's row
above; a single trial's actual error is one draw of the calibration error, so its ratio spreads); chosen in >= 90 % of trials.

Plates (both rings 23 ppm/K, legs 12 ppm/K +- 10 %): reported expansion coefficients against the truth
(relative error of the legs' mean alpha, worst leg, worst ring), held-out error against today's terms:

| preset | fit | alpha mean error | alpha worst leg | beta worst | all within 20 % | held-out / today's |
|---|---|---|---|---|---|---|
"""
    for r in plates:
        text += (
            f"| {r['preset']} | today's terms | {100 * r['today_alpha_mean_error']:.0f} % | "
            f"{100 * r['today_alpha_max_leg_error']:.0f} % | - | - | 1 |\n"
        )
        for fit, label in (("plates", "thermal-plates, steel priors"), ("declared", "thermal-plates, declared")):
            text += (
                f"| {r['preset']} | {label} | {100 * r[f'{fit}_alpha_mean_error']:.0f} % | "
                f"{100 * r[f'{fit}_alpha_max_leg_error']:.0f} % | {100 * r[f'{fit}_beta_max_error']:.0f} % | "
                f"{100 * r[f'{fit}_within_20']:.0f} % | {r[f'{fit}_over_today']:.2f} |\n"
            )
        text += f"| {r['preset']} | auto: plates chosen | | | | {100 * r['selected_share']:.0f} % of trials | |\n"
    text += """
Truths of today's form (control): how often `--terms auto` takes statics or plates for them (target <= 10 %),
and its held-out error against today's fixed terms:

| preset | false selection | auto / today's held-out | sets chosen |
|---|---|---|---|
"""
    for r in control:
        text += (
            f"| {r['preset']} | {100 * r['false_selection_share']:.0f} % | {r['auto_over_today']:.2f} | "
            f"{', '.join(r['auto_terms'])} |\n"
        )
    text += f"""
What `--terms auto` costs: CPU time against the plain calibration its result is (the chosen terms), one after the
other in one process, per trial; and whether candidates started cold (each from the nominal, as before the warm
start) choose the same set (target: at most {AUTO_COST_TARGET:g}x, the same choice):

| truth | preset | auto / plain: median | largest | within {AUTO_COST_TARGET:g}x | same choice as cold candidates |
|---|---|---|---|---|---|
"""
    for r in rows:
        c = r["auto_cost"]
        truth = r["kind"] + (f" {r['size']:g} mm" if r["size"] is not None else "")
        text += (
            f"| {truth} | {r['preset']} | {c['median']:.1f}x | {c['max']:.1f}x | {100 * c['within_5x']:.0f} % | "
            f"{100 * c['same_choice']:.0f} % |\n"
        )
    return text
