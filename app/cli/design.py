"""``subcal design``: the pose set to measure, and the conditions to measure it at (docs/conditions.md)."""

from __future__ import annotations

import argparse
import sys

from app.cli.files import DocumentError, load_model, note, wrap, write_json
from app.cli.output import written as _written
from app.cli.simulate import noise_for_level_checked
from app.services import use_cases
from kinematics.errors import InputError
from kinematics.geometry import get_preset, workspace_for


def cmd_design(args: argparse.Namespace) -> int:
    """``subcal design``: a pose set (and with ``--conditions`` the conditions to measure at)."""
    geometry = load_model(args.model) if args.model else wrap("--preset", get_preset, args.preset, "preset").geometry
    noise = noise_for_level_checked(args.noise_level, args.sigma_reading)
    stroke = None
    if args.stroke_min_mm is not None or args.stroke_max_mm is not None:
        stroke = (args.stroke_min_mm or 0.0, args.stroke_max_mm or float("inf"))
    plan = _condition_plan(args) if args.conditions else None
    if plan is not None and sys.stderr.isatty() and {"gravity-statics", "thermal-plates"} & set(plan["terms"]):
        note(f"designing {args.samples} poses for the full model at {len(plan['calibration'])} conditions (~5 s) ...")
    try:
        doc = use_cases.design(
            geometry,
            workspace_for(geometry),
            noise,
            args.samples,
            scale=args.scale,
            criterion=args.criterion,
            candidates=args.candidates,
            stroke_mm=stroke,
            seed=args.seed,
            plan=plan,
            approach=args.approach,
            leg_terms=tuple(t for t in args.leg_terms.split(",") if t),
        )
    except InputError as exc:  # name the option the user typed
        option = {"stroke_mm": "--stroke-min-mm/--stroke-max-mm"}.get(exc.field, f"--{exc.field.replace('_', '-')}")
        raise DocumentError(option, "", exc.message) from None
    if plan is not None:
        doc["conditions"] = plan
    write_json(doc, args.output)
    where = f" and {len(plan['calibration'])} conditions (+1 held out)" if plan else ""
    if doc.get("term_sigmas"):
        where += " for the full model: " + _term_sigmas_line(doc["term_sigmas"])
    note(f"designed {len(doc['poses'])} poses ({args.criterion}){where}" + _written(args.output))
    note("leg-space terms, were they estimated: " + _term_sigmas_line(doc["leg_term_sigmas"], doc["leg_term_units"]))
    return 0


def _condition_plan(args: argparse.Namespace) -> dict:
    """``--conditions``: the recommended conditions (:func:`kinematics.condition_plan.condition_plan`)."""
    from kinematics.condition_plan import condition_plan

    ranges = {}
    for option, key in (("--elevation-range", "elevation_range"), ("--temperature-range", "temperature_range")):
        try:
            ranges[key] = [float(v) for v in getattr(args, key).split(":")]
        except ValueError:
            raise DocumentError(option, "", "expected min:max, e.g. 20:88") from None
    terms = [t for t in args.terms.split(",") if t]
    try:
        return condition_plan(terms, ranges["elevation_range"], ranges["temperature_range"], args.samples)
    except InputError as exc:
        option = {"elevation_range_deg": "--elevation-range", "temperature_range_c": "--temperature-range"}
        raise DocumentError(option.get(exc.field, f"--{exc.field}"), "", exc.message) from None


def _term_sigmas_line(sigmas: dict, units: dict | None = None) -> str:
    """``gravity-statics 1-sigma 0.012 (a Latin hypercube: 0.020), ...`` of a design's term sigmas."""
    lhs, units = sigmas["latin_hypercube"], units or {}
    return ", ".join(
        f"{term} 1-sigma {value:.3g}{' ' + units[term] if units.get(term, '1') != '1' else ''} "
        f"(a Latin hypercube: {lhs[term]:.3g})"
        for term, value in sigmas.items()
        if term != "latin_hypercube"
    )
