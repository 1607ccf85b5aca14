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

from factors.result import CalibrationResult
from kinematics.errors import InputError
from kinematics.parameters import N_LEGS

FORMATS = {"json": "application/json", "csv": "text/csv", "yaml": "application/yaml"}


def _legs(result: CalibrationResult) -> list[dict[str, Any]]:
    model, std = result.model, result.layout.blocks(result.std)
    has_scale = result.layout.scale_factors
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
    return legs


def export_model(result: CalibrationResult, fmt: str) -> tuple[str, str]:
    """(text, media type) of the calibrated model in ``fmt`` (``json``, ``csv`` or ``yaml``).

    Raises:
        InputError: for an unknown format.
    """
    if fmt not in FORMATS:
        raise InputError("format", f"unknown format {fmt!r}; known {sorted(FORMATS)}")
    if fmt == "json":
        return json.dumps(result.model.to_dict(), indent=1) + "\n", FORMATS[fmt]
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
            "legs": legs,
        }
    }
    return yaml.safe_dump(doc, sort_keys=False), FORMATS[fmt]
