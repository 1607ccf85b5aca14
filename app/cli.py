"""The ``subcal`` command line (SPEC section 4). JSON in and out, mm and deg.

Exit codes: 0 success, 2 bad input (one line on stderr naming file, field and
sample index; no traceback), 1 a failure that is not the user's input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.documents import (
    DocumentError,
    design_document,
    load_model,
    load_session,
    parse_column_map,
    poses_from_doc,
    read_json,
    sanitize,
    wrap,
    write_json,
)
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import PARAMETER_NAMES, PRESETS, Geometry, get_preset
from kinematics.inverse import leg_lengths
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg
from kinematics.session import Noise
from kinematics.simulate import NOISE_LEVELS, noise_for_level, simulate_campaign


def _cmd_presets(args: argparse.Namespace) -> int:
    write_json(
        [
            {
                "name": p.name,
                "description": p.description,
                "geometry": p.geometry.to_dict(),
                "workspace": p.workspace.to_dict(),
            }
            for p in PRESETS.values()
        ],
        args.output,
    )
    return 0


def _cmd_ik(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    poses = poses_deg_to_rad(poses_from_doc(read_json(args.poses), args.poses))
    write_json({"leg_lengths": leg_lengths(model, poses).tolist()}, args.output)
    return 0


def _cmd_fk(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    lengths = poses_from_doc(read_json(args.leg_lengths), args.leg_lengths, key="leg_lengths")
    if np.any(lengths <= 0):
        k = int(np.argmax(np.any(lengths <= 0, axis=1)))
        raise DocumentError(args.leg_lengths, f"leg_lengths[{k}]", "leg lengths must be positive (mm)")
    fk = forward_kinematics(model, lengths)
    poses = poses_rad_to_deg(fk.poses)
    write_json(
        {
            "poses": [p.tolist() if ok else None for p, ok in zip(poses, fk.converged, strict=True)],
            "converged": fk.converged.tolist(),
        },
        args.output,
    )
    bad = np.flatnonzero(~fk.converged)
    if bad.size:
        raise DocumentError(
            args.leg_lengths,
            f"leg_lengths[{bad[0]}]",
            f"no pose of the model reaches these leg lengths (mm); {bad.size} of {len(fk.converged)} unreachable",
        )
    return 0


def truth_document(campaign, scale: float, seed: int) -> dict[str, Any]:
    """The ``--truth`` file of a simulated campaign: true parameters and geometry (mm)."""
    return {
        "geometry": campaign.truth.to_dict(),
        "parameters": [
            {"name": n, "value": float(v)} for n, v in zip(PARAMETER_NAMES, campaign.true_parameters, strict=True)
        ],
        "calibration_poses": poses_rad_to_deg(campaign.calibration_poses).tolist(),
        "validation_poses": poses_rad_to_deg(campaign.validation_poses).tolist(),
        "seed": seed,
        "scale": scale,
    }


def _cmd_simulate(args: argparse.Namespace) -> int:
    preset = wrap("--preset", get_preset, args.preset, "preset")
    try:
        noise = noise_for_level(args.noise_level, args.sigma_reading)
        campaign = simulate_campaign(
            preset.geometry,
            preset.workspace,
            noise,
            n_samples=args.samples,
            n_validation=args.validation_samples,
            scale=args.scale,
            seed=args.seed,
            impulse_probability=args.impulse_probability,
        )
    except ValueError as exc:
        raise DocumentError("arguments", "", str(exc)) from None
    meta = {"preset": preset.name, "noise_level": args.noise_level, "sigma_reading": args.sigma_reading}
    session = campaign.session.to_dict()
    session["geometry"] = {"preset": preset.name}
    session["metadata"].update(meta)
    write_json(session, args.output)
    if args.truth:
        write_json(truth_document(campaign, args.scale, args.seed), args.truth)
    if args.validation:
        validation = campaign.validation.to_dict()
        validation["geometry"] = {"preset": preset.name}
        validation["metadata"].update(meta)
        write_json(validation, args.validation)
    return 0


def _validation_summary(
    model: Geometry, nominal: Geometry, validation_path: str, truth_path: str | None, registration=None
) -> dict:
    from factors.validation import validate_model

    validation = load_session(validation_path)
    truth = load_model(truth_path) if truth_path else None
    return wrap(validation_path, validate_model, model, nominal, validation, truth, registration)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from app.report import render_report
    from factors.solver import CalibrationOptions, calibrate

    geometry = load_model(args.geometry) if args.geometry else None
    noise = None
    if args.position_sigma_mm is not None or args.orientation_sigma_deg is not None:
        noise = wrap(
            "arguments",
            Noise,
            args.position_sigma_mm if args.position_sigma_mm is not None else float("nan"),
            args.orientation_sigma_deg if args.orientation_sigma_deg is not None else float("nan"),
            args.leg_sigma_mm,
        )
    session = load_session(args.session, geometry, noise, parse_column_map(args.csv_columns, "--csv-columns"))
    prior = None if args.prior_sigma_mm is not None and args.prior_sigma_mm <= 0 else args.prior_sigma_mm
    options = wrap(
        "arguments",
        CalibrationOptions,
        method=args.method,
        prior_sigma_mm=prior,
        huber_k=args.huber_k,
        scale_factors=args.scale_factors,
    )
    if sys.stderr.isatty() and session.n_samples > 2000:
        print(f"subcal: calibrating {session.n_samples} samples ({options.method}) ...", file=sys.stderr)
    result = wrap(args.session, calibrate, session, options)
    if args.validation:
        result.validation = _validation_summary(
            result.model, result.nominal, args.validation, args.truth, result.registration
        )
    doc = sanitize(result.to_dict())
    write_json(doc, args.output)
    if args.report:
        with open(args.report, "w") as fh:
            fh.write(render_report(doc))
    for warning in result.warnings:
        print(f"subcal: warning: {warning}", file=sys.stderr)
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    doc = read_json(args.result)
    model = load_model(args.result)
    nominal = (
        wrap(args.result, Geometry.from_dict, doc["nominal"], "nominal")
        if isinstance(doc, dict) and "nominal" in doc
        else load_session(args.validation).geometry
    )
    registration = doc.get("registration") if isinstance(doc, dict) else None
    write_json(_validation_summary(model, nominal, args.validation, args.truth, registration), args.output)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from app.report import render_report

    doc = read_json(args.result)
    if not isinstance(doc, dict) or "parameters" not in doc or "covariance" not in doc:
        raise DocumentError(args.result, "", "not a calibration Result document (no parameters/covariance)")
    previous = read_json(args.previous) if args.previous else None
    html = wrap(args.previous or args.result, render_report, doc, previous)
    if args.output in (None, "-"):
        sys.stdout.write(html)
    else:
        with open(args.output, "w") as fh:
            fh.write(html)
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    from kinematics.design import design_poses

    preset = wrap("--preset", get_preset, args.preset, "preset")
    noise = noise_for_level(args.noise_level, args.sigma_reading)
    stroke = None
    if args.stroke_min_mm is not None or args.stroke_max_mm is not None:
        stroke = (args.stroke_min_mm or 0.0, args.stroke_max_mm or float("inf"))
    try:
        d = design_poses(
            preset.geometry,
            preset.workspace,
            noise,
            args.samples,
            scale=args.scale,
            criterion=args.criterion,
            n_candidates=args.candidates,
            stroke_mm=stroke,
            seed=args.seed,
        )
    except ValueError as exc:
        raise DocumentError("arguments", "", str(exc)) from None
    write_json(design_document(d), args.output)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from factors.drift import compare

    a, b = read_json(args.a), read_json(args.b)
    try:
        doc = compare(a, b)
    except InputError as exc:
        source = args.a if exc.field.startswith("a") else args.b
        raise DocumentError(source, exc.field, exc.message) from None
    write_json(doc, args.output)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from benchmarks import run_bench

    return run_bench(args)


def _cmd_serve(args: argparse.Namespace) -> int:
    from app.server import serve

    return serve(args.host, args.port)


def _cmd_worker(args: argparse.Namespace) -> int:
    from app.server import run_worker

    return run_worker()


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of all subcommands."""
    parser = argparse.ArgumentParser(prog="subcal", description="Stewart-platform actuator calibration (mm, deg).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("presets", help="list geometry presets")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_presets)

    p = sub.add_parser("ik", help="inverse kinematics: poses (mm, deg) -> leg lengths (mm)")
    p.add_argument("--model", required=True, help="Geometry or Result file, or a preset name")
    p.add_argument("--poses", required=True, help='{"poses": [[x, y, z, roll, pitch, yaw], ...]}')
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics: leg lengths (mm) -> poses (mm, deg)")
    p.add_argument("--model", required=True, help="Geometry or Result file, or a preset name")
    p.add_argument("--leg-lengths", required=True, help='{"leg_lengths": [[l1, ..., l6], ...]}')
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_fk)

    p = sub.add_parser("simulate", help="simulate a measurement session (SPEC section 6)")
    p.add_argument("--preset", default="paper")
    p.add_argument("--samples", type=int, default=50)
    p.add_argument("--validation-samples", type=int, default=30)
    p.add_argument("--scale", type=float, default=1.0, help="workspace scale (1, 0.5, 0.2, 0.1)")
    p.add_argument("--noise-level", choices=sorted(NOISE_LEVELS), default="mid")
    p.add_argument("--sigma-reading", type=int, choices=(3, 1), default=3, help='the paper\'s "+-" is this many sigma')
    p.add_argument("--impulse-probability", type=float, default=0.05)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", default="-")
    p.add_argument("--truth", help="write the true parameters and geometry here")
    p.add_argument("--validation", help="write held-out validation samples here")
    p.set_defaults(fn=_cmd_simulate)

    p = sub.add_parser("calibrate", help="estimate the 42 parameters of a session")
    p.add_argument("session", help="Session JSON (or .csv, or - for stdin)")
    p.add_argument("-o", "--output", default="-")
    p.add_argument("--method", choices=("robust", "huber", "least-squares"), default="robust")
    p.add_argument("--prior-sigma-mm", type=float, default=10.0, help="0 switches the priors off")
    p.add_argument("--huber-k", type=float, default=None)
    p.add_argument("--scale-factors", action="store_true", help="48-parameter model: a length-scale error per leg")
    p.add_argument("--report", help="also write the HTML report here")
    p.add_argument("--validation", help="held-out Session to fill the result's validation block")
    p.add_argument("--truth", help="truth file: validation by the paper's metric")
    p.add_argument("--geometry", help="for CSV sessions: Geometry file or preset name")
    p.add_argument("--position-sigma-mm", type=float, help="for CSV sessions")
    p.add_argument("--orientation-sigma-deg", type=float, help="for CSV sessions")
    p.add_argument("--leg-sigma-mm", type=float, default=0.0, help="for CSV sessions")
    p.add_argument(
        "--csv-columns", help='for CSV exports: "l1=Leg 1,...,x=X,...,qw=Q0" (our name = the file\'s header)'
    )
    p.set_defaults(fn=_cmd_calibrate)

    p = sub.add_parser("validate", help="accuracy of a model on held-out samples")
    p.add_argument("result", help="Result (or Geometry) file")
    p.add_argument("validation", help="validation Session file")
    p.add_argument("--truth", help="truth file: adds the paper's metric")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_validate)

    p = sub.add_parser("report", help="self-contained HTML report of a Result")
    p.add_argument("result")
    p.add_argument("--previous", help="an earlier Result of the same actuator: adds a drift section")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_report)

    p = sub.add_parser("design", help="choose poses that identify the parameters best")
    p.add_argument("--preset", default="paper")
    p.add_argument("--samples", type=int, default=50)
    p.add_argument("--scale", type=float, default=1.0, help="workspace scale of the measurable region")
    p.add_argument("--criterion", choices=("d-optimal", "validation"), default="d-optimal")
    p.add_argument("--noise-level", choices=sorted(NOISE_LEVELS), default="mid")
    p.add_argument("--sigma-reading", type=int, choices=(3, 1), default=3)
    p.add_argument("--candidates", type=int, default=2000)
    p.add_argument("--stroke-min-mm", type=float)
    p.add_argument("--stroke-max-mm", type=float)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_design)

    p = sub.add_parser("compare", help="drift between two calibrations of one actuator")
    p.add_argument("a", help="earlier Result")
    p.add_argument("b", help="later Result")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=_cmd_compare)

    p = sub.add_parser("bench", help="benchmarks: kinematics, speed, paper, service, memory")
    p.add_argument("which", choices=("kinematics", "speed", "paper", "service", "memory", "design"))
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--json", help="write every number here")
    p.add_argument("--markdown", help="write the figures as a Markdown section here")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--scheduler", help="Dask distributed scheduler address (bench paper)")
    p.add_argument("--quick", action="store_true", help="one cell, for tests")
    p.set_defaults(fn=_cmd_bench)

    p = sub.add_parser("serve", help="run the REST service")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.set_defaults(fn=_cmd_serve)

    p = sub.add_parser("worker", help="run a job worker on the shared database")
    p.set_defaults(fn=_cmd_worker)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except DocumentError as exc:
        print(f"subcal: error: {exc}", file=sys.stderr)
        return 2
    except InputError as exc:
        print(f"subcal: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("subcal: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
