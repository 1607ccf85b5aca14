"""The calibrated model for control systems: JSON (the Geometry document), CSV, or YAML with sigmas.

Units: mm (joints, offsets), dimensionless length scales; each value with its
1-sigma from the calibration's covariance. Joint values are the calibrated
joints (nominal plus the estimated offsets), in the frames of docs/formats.md.
"""

from __future__ import annotations

import csv
import io
import json
from typing import Any

from factors.result.document import CalibrationResult
from kinematics.conditions import STATICS_KEYS
from kinematics.errors import InputError
from kinematics.parameters import N_LEGS

FORMATS = {
    "json": "application/json",
    "csv": "text/csv",
    "yaml": "application/yaml",
    "compensation": "application/json",
}


def _legs(result: CalibrationResult) -> list[dict[str, Any]]:
    model, std = result.model, result.layout.blocks(result.std)
    has_scale = result.layout.scale_factors
    values = result.layout.blocks(result.theta)
    legs = []
    for i in range(N_LEGS):
        legs.append(
            {
                "leg": i + 1,
                "platform_joint_mm": model.platform_joints[i].tolist(),
                "platform_joint_sigma_mm": std[i, 0:3].tolist(),
                "base_joint_mm": model.base_joints[i].tolist(),
                "base_joint_sigma_mm": std[i, 4:7].tolist(),
                "length_offset_mm": float(model.length_offsets[i]),
                "length_offset_sigma_mm": float(std[i, 3]),
                "length_scale": float(model.length_scales[i]),
                "length_scale_sigma": float(std[i, 7] * model.length_scales[i]) if has_scale else 0.0,
            }
        )
        for name, column in _leg_term_columns(result.layout):
            legs[-1][f"{name}_mm"] = float(values[i, column])
            legs[-1][f"{name}_sigma_mm"] = float(std[i, column])
    return legs


def _leg_term_columns(layout) -> list[tuple[str, int]]:
    """(export name, column in a leg block) of the leg terms' coefficients (backlash, pitch_sin, pitch_cos,
    stroke linear and square, and the stroke spline's S-curve and its two bends; docs/estimator.md, "Leg-space
    terms")."""
    names = {"bk": "backlash", "pa": "pitch_sin", "pb": "pitch_cos", "sl": "stroke_linear", "sq": "stroke_square"}
    names |= {"sa": "stroke_s_curve", "sb": "stroke_bend_trend", "sc": "stroke_bend_curvature"}
    return [(names[p], layout.column(p)) for t in layout.leg_terms for p in layout.prefixes(t)]


def export_model(result: CalibrationResult, fmt: str, reference_pose_deg=None) -> tuple[str, str]:
    """(text, media type) of the calibrated model in ``fmt`` (``json``, ``csv``, ``yaml`` or ``compensation``).

    ``reference_pose_deg``: (6,) the compensation table's pose (mm, deg; default home).

    Raises:
        InputError: for an unknown format.
    """
    if fmt not in FORMATS:
        raise InputError("format", f"unknown format {fmt!r}; known {sorted(FORMATS)}")
    if fmt == "json":
        return json.dumps(result.model.to_dict(), indent=1) + "\n", FORMATS[fmt]
    if fmt == "compensation":
        return json.dumps(compensation_document(result, reference_pose_deg), indent=1) + "\n", FORMATS[fmt]
    legs = _legs(result)
    if fmt == "csv":
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        values = ("px_mm", "py_mm", "pz_mm", "bx_mm", "by_mm", "bz_mm", "offset_mm", "scale")
        writer.writerow(["leg", *values, *(f"sigma_{v}" for v in values)])
        for leg in legs:
            value = [*leg["platform_joint_mm"], *leg["base_joint_mm"], leg["length_offset_mm"], leg["length_scale"]]
            sigma = [*leg["platform_joint_sigma_mm"], *leg["base_joint_sigma_mm"], leg["length_offset_sigma_mm"]]
            writer.writerow([leg["leg"], *value, *sigma, leg["length_scale_sigma"]])
        return out.getvalue(), FORMATS[fmt]
    import yaml

    doc = {
        "subcal_model": {
            "software": f"subcal {result.software_version}",
            "units": {"length": "mm", "angle": "deg", "length_scale": "mm of leg per mm commanded"},
            "home_height_mm": result.model.home_height,
            "commanded_length": "(|t + R p_i - b_i| - length_offset_i) / length_scale_i",
            "usable": result.usable,
            **(_leg_terms_block(result.layout) if result.layout.leg_terms else {}),
            "legs": legs,
            **_terms_block(result),
        }
    }
    return yaml.safe_dump(doc, sort_keys=False), FORMATS[fmt]


def _leg_terms_block(layout) -> dict[str, Any]:
    """The YAML's leg-term keys: the command formula, the pitch lead and the stroke range it uses."""
    return {
        "leg_terms_command": leg_terms_command(layout),
        **({"pitch_lead_mm": layout.pitch_lead_mm} if layout.pitch else {}),
        **({"stroke_range_mm": [list(r) for r in layout.stroke_mm]} if layout.stroke else {}),
    }


def leg_terms_command(layout) -> str:
    """How a controller applies the model's leg terms to a command (docs/estimator.md, "Leg-space terms")."""
    parts = {
        "backlash": "backlash_mm_i d_i (d_i = +1 when leg i moves up to its command, -1 when it moves down)",
        "pitch": f"pitch_sin_mm_i sin(2 pi l_i / {layout.pitch_lead_mm:g}) + pitch_cos_mm_i cos(2 pi l_i / "
        f"{layout.pitch_lead_mm:g})"
        if layout.pitch
        else "",
        "stroke": "stroke_linear_mm_i u_i + stroke_square_mm_i u_i^2 (u_i the command over stroke_range_mm_i "
        "mapped to -1..1; no stroke_linear_mm with the scale errors: 0)",
    }
    change = " + ".join(parts[t] for t in layout.leg_terms)
    return (
        f"commanded_length_i - ({change}) / length_scale_i, l_i the command itself (a fixed point: iterate "
        "from the command without the terms; docs/estimator.md, Leg-space terms)"
    )


def terms_header(result: CalibrationResult) -> str | None:
    """A one-line warning for exports of a model with condition or leg terms (None without terms)."""
    terms = result.condition_terms
    legs = ",".join(result.layout.leg_terms)
    if legs and (terms is None or not terms.terms):
        return f"{legs}; the Geometry commands without them: yaml carries each leg's coefficients"
    if terms is None or not terms.terms:
        return None
    statics = " (at home: the statics' pose dependence stays in the terms)" if terms.statics is not None else ""
    return (
        f"{','.join(terms.terms)}; the Geometry is the model at its reference conditions "
        f"({terms.reference[0]:.6g} deg, {terms.reference[1]:.6g} C){statics}: yaml carries the terms, compensation "
        "a table" + (f"; the leg terms ({legs}) per leg in yaml" if legs else "")
    )


def _terms_block(result: CalibrationResult) -> dict[str, Any]:
    """The condition terms with their sigmas, for the YAML model (empty without terms)."""
    terms = result.condition_terms
    if terms is None or not terms.terms:
        return {}
    std = result.layout.blocks(result.std)
    layout = result.layout
    legs = []
    for i in range(N_LEGS):
        leg: dict[str, Any] = {"leg": i + 1}
        if terms.gravity is not None:
            leg["gravity_a_mm"], leg["gravity_b_mm"] = terms.gravity[i].tolist()
            leg["gravity_a_sigma_mm"] = float(std[i, layout.column("ga")])
            leg["gravity_b_sigma_mm"] = float(std[i, layout.column("gb")])
        if terms.statics is not None:
            for k, key in enumerate(STATICS_KEYS):
                leg[f"statics_{key}_mm"] = float(terms.statics[i, k])
                leg[f"statics_{key}_sigma_mm"] = float(std[i, layout.column("s" + key)])
        if terms.thermal is not None:
            leg["thermal_per_k"] = float(terms.thermal[i])
            leg["thermal_sigma_per_k"] = float(std[i, layout.column("ta")])
        legs.append(leg)
    formula = (
        "(|L_i| (1 - alpha_i dT) - length_offset_i - a_i (cos el - cos el_ref) - b_i (sin el - sin el_ref)"
        + (" - f_i(q, el) . s_i" if terms.statics is not None else "")
        + (" + dT (beta_base u_i . b_i - beta_platform u_i . R p_i)" if terms.plates is not None else "")
        + ") / length_scale_i, dT = T - T_ref (docs/conditions.md)"
    )
    block: dict[str, Any] = {
        "reference": {"elevation_deg": float(terms.reference[0]), "temperature_c": float(terms.reference[1])},
        "commanded_length_at_conditions": formula,
        "legs": legs,
    }
    if terms.plates is not None:  # shared by the legs: leg 1's column holds it
        block["thermal_plates"] = {
            "base_per_k": float(terms.plates[0]),
            "base_sigma_per_k": float(std[0, layout.column("tb")]),
            "platform_per_k": float(terms.plates[1]),
            "platform_sigma_per_k": float(std[0, layout.column("tp")]),
        }
    return {"condition_terms": block}


def _reference_pose(model, pose_deg):
    """(6,) the compensation's pose (mm, rad): home, or ``pose_deg`` (mm, deg) checked against the limits."""
    import numpy as np

    from kinematics.inverse import leg_lengths
    from kinematics.limits import check_command
    from kinematics.rotations import poses_deg_to_rad

    q0 = model.home_pose if pose_deg is None else poses_deg_to_rad(np.asarray(pose_deg, dtype=float))
    with np.errstate(all="ignore"):
        check_command(model, q0[None], leg_lengths(model, q0[None]), "reference_pose", overridable=False)
    return q0


def compensation_document(
    result: CalibrationResult, reference_pose_deg=None, n_workspace_poses: int = 100
) -> dict[str, Any]:
    """The ``compensation`` export: per-axis polynomials in elevation and temperature (docs/conditions.md).

    Args:
        result: a calibration with condition terms.
        reference_pose_deg: (6,) pose the table is fitted at (mm, deg); default home. Checked against
            the declared workspace and stroke.
        n_workspace_poses: Latin-hypercube poses the table's residual over the workspace is measured on.

    Raises:
        InputError: for a model without condition terms, or a reference pose outside the limits.
    """
    import numpy as np

    from kinematics.compensation import AXES, BASIS, compensation_table
    from kinematics.simulate import workspace_poses

    terms = result.condition_terms
    if terms is None or not terms.terms:
        raise InputError("format", "the model has no condition terms: there is nothing to compensate")
    model = result.model
    q0 = _reference_pose(model, reference_pose_deg)
    table = compensation_table(model, terms, workspace_poses(model, n_workspace_poses), reference_pose=q0)
    ref = terms.reference

    def per_axis(values) -> dict[str, float]:
        return {axis: float(v) for axis, v in zip(AXES, values, strict=True)}

    return {
        "subcal_compensation": {
            "software": f"subcal {result.software_version}",
            "apply": "command target + correction (per axis) with the model at its reference conditions "
            "(format=json or yaml without the condition terms)",
            "reference_pose": {
                "pose": [*table.reference_pose[:3].tolist(), *np.rad2deg(table.reference_pose[3:]).tolist()],
                "units": "mm, deg",
            },
            "reference_conditions": {"elevation_deg": float(ref[0]), "temperature_c": float(ref[1])},
            "basis": list(BASIS),
            "variables": {"e": f"(elevation_deg - {ref[0]:.6g}) / 90", "t": f"temperature_c - {ref[1]:.6g}"},
            "coefficients": {axis: c.tolist() for axis, c in zip(AXES, table.coefficients, strict=True)},
            "elevation_range_deg": table.elevation_range_deg.tolist(),
            "temperature_range_c": table.temperature_range_c.tolist(),
            "calibrated_range": terms.to_dict().get("range"),
            "fit_max_at_reference_pose": per_axis(table.fit_max),
            "workspace_residual": {
                "rms": per_axis(table.workspace_rms),
                "max": per_axis(table.workspace_max),
                "n_poses": table.n_workspace_poses,
                "note": "the table is fitted at the reference pose only: elsewhere in the workspace it misses "
                "the model's correction by this much (mm, deg)",
            },
        }
    }
