"""The report's "conditions" section: condition terms +- 2 sigma, their tests, and the command error
over elevation and temperature (the calibrated range and beyond, extrapolation marked) against the
static model (docs/conditions.md). Units mm, deg, C; expansion coefficients in ppm/K."""

from __future__ import annotations

from typing import Any

import numpy as np

from factors.result.document import CalibrationResult
from kinematics.conditions import STATICS_KEYS
from kinematics.parameters import N_LEGS
from kinematics.statics import STANDARD_GRAVITY


def error_curves(result: CalibrationResult, conditions: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per condition (C, 2): predicted RMS command position error with the terms (mm), and the RMS position
    error the static model makes there by ignoring them (mm, as the estimated terms say), each (C,)."""
    from kinematics.compensation import pose_corrections

    terms = result.condition_terms
    with_terms = np.array([np.sqrt(result.predicted_squared_errors_at(poses, c)[0].mean()) for c in conditions])
    if not terms.terms:
        return with_terms, with_terms
    dq = pose_corrections(result.model, terms, poses, conditions)  # (P, C, 6)
    static = np.nanmean(np.sum(dq[..., :3] ** 2, axis=-1), axis=0)
    return with_terms, np.sqrt(static + with_terms**2)


def _figure(result: CalibrationResult) -> str:
    import matplotlib.pyplot as plt

    from app.web.report_figures import png

    c = result.conditions
    from kinematics.simulate import workspace_poses

    poses = workspace_poses(result.model, 40)
    el = np.linspace(0.0, 90.0, 19)
    t_low, t_high = c.data_range[1]
    T = np.linspace(t_low - 10.0, t_high + 10.0, 15)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), sharey=True)
    for ax, x, grid, span, label in (
        (axes[0], el, np.stack([el, np.full_like(el, c.reference[1])], 1), c.data_range[0], "elevation (deg)"),
        (axes[1], T, np.stack([np.full_like(T, c.reference[0]), T], 1), c.data_range[1], "temperature (C)"),
    ):
        with_terms, static = error_curves(result, grid, poses)
        ax.plot(x, static, "--", color="tab:red", label="static model (terms ignored)")
        ax.plot(x, with_terms, color="tab:blue", label="with the condition terms (predicted)")
        ax.axvspan(x[0], span[0], color="0.9")
        ax.axvspan(span[1], x[-1], color="0.9", label="extrapolated (outside the data)")
        ax.set_xlabel(label)
        ax.set_xlim(x[0], x[-1])
    axes[0].set_ylabel("RMS command position error (mm)")
    axes[0].set_title(f"over elevation at {c.reference[1]:.1f} C")
    axes[1].set_title(f"over temperature at {c.reference[0]:.1f} deg")
    axes[1].legend(fontsize=8)
    return png(fig)


def conditions_section(result: CalibrationResult) -> dict[str, Any] | None:
    """The template's ``conditions`` context, or None for a result without condition terms."""
    c = result.conditions
    if c is None:
        return None
    layout, std = result.layout, result.layout.blocks(result.std)
    terms = result.condition_terms
    payload = result.nominal.payload
    rows = []
    for i in range(N_LEGS):
        row = [str(i + 1)]
        if terms.gravity is not None:
            for k, col in enumerate(("ga", "gb")):
                row.append(f"{terms.gravity[i, k]:+.4f} +- {2 * std[i, layout.column(col)]:.4f}")
        if terms.statics is not None:
            for k, key in enumerate(STATICS_KEYS):
                row.append(f"{terms.statics[i, k]:+.4f} +- {2 * std[i, layout.column('s' + key)]:.4f}")
            if payload is not None:  # s_w = -c m g: the compliance, um per kN
                weight = payload.mass_kg * STANDARD_GRAVITY
                row.append(
                    f"{-1e6 * terms.statics[i, 0] / weight:.2f} +- {2e6 * std[i, layout.column('sw')] / weight:.2f}"
                )
        if terms.thermal is not None:
            row.append(f"{1e6 * terms.thermal[i]:.2f} +- {2e6 * std[i, layout.column('ta')]:.2f}")
        rows.append(row)
    header = ["leg"] + (["a (mm)", "b (mm)"] if terms.gravity is not None else [])
    header += [f"statics {key} (mm)" for key in STATICS_KEYS] if terms.statics is not None else []
    header += ["compliance (um/kN)"] if terms.statics is not None and payload is not None else []
    header += ["alpha (ppm/K)"] if terms.thermal is not None else []
    tests = test_rows(c)
    return {
        "reference": f"{c.reference[0]:.2f} deg, {c.reference[1]:.2f} C",
        "range": f"elevation {c.data_range[0][0]:g}-{c.data_range[0][1]:g} deg, "
        f"temperature {c.data_range[1][0]:g}-{c.data_range[1][1]:g} C",
        "kept": ", ".join(c.terms) or "none (the model is static)",
        "header": header,
        "rows": rows,
        "tests": tests,
        "expansion": expansion_rows(result),
        "figure": _figure(result),
    }


def test_rows(block) -> list[list[str]]:
    """(term, LR, parameters, p, AIC gain, BIC gain, verdict) of each test of a conditions or leg-terms block."""
    return [
        [
            t.term,
            f"{t.lr_statistic:.4g}",
            str(t.n_parameters),
            "< 1e-12" if t.p_value < 1e-12 else f"{t.p_value:.3g}",
            f"{t.delta_aic:+.1f}",
            f"{t.delta_bic:+.1f}",
            "supported" if t.supported else "not supported" + (" (dropped)" if t.term in block.dropped else ""),
        ]
        for t in block.tests
    ]


# the report's column title of each leg-term coefficient
COLUMN_TITLES = {
    "bk": "backlash k (mm, +- 2 sigma)",
    "pa": "pitch sine (mm, +- 2 sigma)",
    "pb": "pitch cosine (mm, +- 2 sigma)",
    "sl": "stroke u (mm, +- 2 sigma)",
    "sq": "stroke u^2 (mm, +- 2 sigma)",
    "sa": "stroke spline S-curve (mm, +- 2 sigma)",
    "sb": "stroke spline bend trend (mm, +- 2 sigma)",
    "sc": "stroke spline bend curvature (mm, +- 2 sigma)",
}


def leg_terms_section(result: CalibrationResult) -> dict[str, Any] | None:
    """The template's ``leg_terms`` context (each leg term's coefficients +- 2 sigma per leg, mm, and the tests),
    or None."""
    block = result.leg_terms
    if block is None:
        return None
    layout = result.layout
    columns = [(p, layout.column(p)) for t in layout.leg_terms for p in layout.prefixes(t)]
    values, sigma = layout.blocks(result.theta), layout.blocks(result.std)
    rows = [[str(i + 1), *(f"{values[i, c]:+.4f} +- {2 * sigma[i, c]:.4f}" for _, c in columns)] for i in range(N_LEGS)]
    return {
        "columns": [COLUMN_TITLES[p] for p, _ in columns],
        "kept": ", ".join(block.terms) or "none",
        "approach": block.approach,
        "rows": rows,
        "tests": test_rows(block),
        "stroke_shape": None if block.stroke_smoothness is None else block.stroke_smoothness.sentence,
    }


# a coefficient whose posterior sigma is above this share of its prior's was set by the prior, not the data
PRIOR_DOMINATED_SHARE = 0.7


def expansion_rows(result: CalibrationResult) -> list[list[str]]:
    """Rows (what, estimate +- 2 sigma ppm/K, prior ppm/K, declared material and its range, remark) of the
    expansion coefficients: the legs' mean alpha and, with ``thermal-plates``, each ring's beta. The remark
    flags an estimate outside the declared material's range and one the data hardly moved from its prior."""
    from kinematics.materials import plausible_range

    layout, options = result.layout, result.options
    if not layout.thermal:
        return []
    std = layout.blocks(result.std)
    blocks = layout.blocks(result.theta)
    entries = [("legs (mean alpha)", "legs", "ta", blocks[:, layout.column("ta")].mean(), std[:, layout.column("ta")])]
    if layout.plates:
        for what, part, col in (("base ring beta", "base", "tb"), ("platform ring beta", "platform", "tp")):
            entries.append((what, part, col, blocks[0, layout.column(col)], std[:1, layout.column(col)]))
    rows = []
    for what, part, _, value, sigmas in entries:
        mean, prior_sigma = options.expansion_prior(part)
        sigma = float(np.sqrt(np.mean(sigmas**2)))  # per leg for alpha: the typical leg's
        material = getattr(options.materials, part) if options.materials is not None else None
        remarks = []
        if material is not None:
            low, high = plausible_range(material)
            if not low <= value <= high:
                remarks.append(f"outside {material}'s {1e6 * low:.1f}-{1e6 * high:.1f} ppm/K")
        if sigma > PRIOR_DOMINATED_SHARE * prior_sigma:
            remarks.append("set mostly by the prior (the data hardly determine it)")
        rows.append(
            [
                what,
                f"{1e6 * value:.2f} +- {2e6 * sigma:.2f}",
                f"{1e6 * mean:.2f} +- {2e6 * prior_sigma:.2f}",
                material or "not declared",
                "; ".join(remarks) or "-",
            ]
        )
    return rows
