"""``subcal collimation fit|predict|simulate`` and ``subcal table`` (docs/collimation.md): wavefront-sensor data in,
a collimation model, and with a calibrated actuator the command table out. mm, deg, C."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cli.files import DocumentError, load_result, note, read_json, read_text, wrap, write_json
from kinematics.errors import InputError


def cmd_collimation(args: argparse.Namespace) -> int:
    """``subcal collimation ...`` (module docstring)."""
    return {"fit": _fit, "predict": _predict, "simulate": _simulate}[args.action](args)


def _fit(args) -> int:
    from app.services.collimations import fit_document

    csv = not args.data.lower().endswith(".json")
    model, data = wrap(
        args.data, fit_document, read_text(args.data), csv, args.terms, args.columns, args.temperature_columns
    )
    write_json(model, args.output)
    for warning in model["warnings"]:
        note(warning)
    axes = ", ".join(f"{a} [{', '.join(f['terms'])}] {f['scale']:.3g}" for a, f in model["axes"].items())
    note(f"{model['n_rows']} rows, {len(model['outliers'])} set aside as bad solutions; axes (terms, 1-sigma): {axes}")
    if not model["model_adequate"]:
        note("MODEL NOT ADEQUATE: " + "; ".join(model["reasons"]))
    if args.report:
        from app.web.collimation_report import collimation_report

        Path(args.report).write_text(collimation_report(model, data))
        note(f"report written to {args.report}")
    return 0


def _load_model(path: str):
    from factors.collimation.model import CollimationModel

    return wrap(path, CollimationModel.from_dict, read_json(path))


def _predict(args) -> int:
    from app.services.collimations import predict_document

    model = _load_model(args.model)
    out = wrap("--time", predict_document, model, args.elevation_deg, args.temperature_c, args.time)
    for warning in out["warnings"]:
        note(warning)
    if args.json:
        write_json({k: v for k, v in out.items() if k != "warnings"}, "-")
        return 0
    for axis, v in out.items():
        if axis != "warnings":
            print(f"{axis} {v['value']:.6g} +- {v['sigma']:.3g}")
    return 0


def _simulate(args) -> int:
    from factors.collimation.simulate import simulate_collimation

    try:
        sim = simulate_collimation(args.rows, args.seed, args.bad_share, args.confounded)
    except ValueError as exc:
        raise DocumentError("--rows", "", str(exc)) from None
    from datetime import UTC, datetime

    rows = sim.data.to_dict()["rows"]
    for row in rows:  # times as an observatory logs them
        row["time"] = datetime.fromtimestamp(row["time"], UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    header = list(rows[0])
    cell = lambda v: v if isinstance(v, str) else f"{v:.9g}"  # noqa: E731
    text = ",".join(header) + "\n" + "".join(",".join(cell(r[h]) for h in header) + "\n" for r in rows)
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
    note(f"{len(rows)} rows, {int(sim.bad.sum())} bad wavefront solutions (seed {args.seed})")
    return 0


def cmd_table(args: argparse.Namespace) -> int:
    """``subcal table``: leg lengths over elevations x temperatures, each with its 1-sigma (mm)."""
    from app.services.collimations import table_of

    result = load_result(args.model)
    collimation = _load_model(args.collimation)
    try:
        table = table_of(result, collimation, args.elevations, args.temperatures, args.time)
    except InputError as exc:
        field = exc.field if exc.field.startswith("grid") else f"--{exc.field}"
        raise DocumentError("table", field, exc.message) from None
    for line in (*table.notes, *table.warnings):
        note(line)
    if args.output.lower().endswith(".json"):
        write_json(table.to_dict(), args.output)
    elif args.output == "-":
        sys.stdout.write(table.to_csv())
    else:
        Path(args.output).write_text(table.to_csv())
    if args.polynomial:
        write_json(table.polynomial, args.polynomial)
    worst = max(table.polynomial[f"l{i + 1}"]["max_error_mm"] for i in range(6))
    note(f"{table.leg_lengths.shape[0]} points; the polynomial form's largest error over the grid {worst:.2g} mm")
    return 0
