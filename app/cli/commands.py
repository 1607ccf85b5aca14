"""The ``subcal`` commands of one file each: presets, ik, fk, calibrate, validate, register, report,
compare, export, bench, serve, worker (docs/formats.md). JSON in and out, mm and deg.

The commands are thin: file handling is :mod:`app.cli.files`, the work is
:mod:`app.services.use_cases` (shared with the REST service). :mod:`app.cli.main` imports this
module only when one of them runs, so that ``subcal --help`` stays light.
"""

from __future__ import annotations

import argparse
import os
import sys

from app.cli.files import (
    DocumentError,
    load_model,
    load_model_and_terms,
    load_result,
    load_session,
    load_truth,
    note,
    progress,
    read_json,
    wrap,
    write_json,
    write_text,
)
from app.cli.output import accuracy_line
from app.cli.output import now_text as _now
from app.cli.output import written as _written
from app.core.formats import parse_column_map, pose_from_text, rows_from_doc
from app.services import use_cases
from kinematics.errors import InputError
from kinematics.session import Noise

NOISE_LEVELS = ("high", "low", "mid")
EXIT_NOT_USABLE = 3  # the result and report are written, marked not usable


def cmd_presets(args: argparse.Namespace) -> int:
    write_json(use_cases.presets(), args.output)
    return 0


def _conditions_from_args(args: argparse.Namespace):
    """(2,) conditions of ``--elevation-deg`` and ``--temperature-c``, or None when neither is given."""
    from kinematics.conditions import parse_conditions

    if args.elevation_deg is None and args.temperature_c is None:
        return None
    if args.elevation_deg is None or args.temperature_c is None:
        raise DocumentError("arguments", "", "give both --elevation-deg (deg) and --temperature-c (degrees Celsius)")
    doc = {"elevation_deg": args.elevation_deg, "temperature_c": args.temperature_c}
    return wrap("arguments", parse_conditions, doc, "conditions")


def _kinematics(args: argparse.Namespace, path: str, field: str, use_case) -> dict:
    """Run ``use_case`` (IK or FK) on the rows ``field`` of the file ``path`` with the model and conditions of
    ``args``, and write its answer."""
    model, terms, leg_terms = load_model_and_terms(args.model, args.approach)
    rows = wrap(path, rows_from_doc, read_json(path), field)
    conditions = _conditions_from_args(args)
    doc = wrap(path, use_case, model, rows, allow_outside_limits=args.allow_outside_limits, terms=terms,
               conditions=conditions, leg_terms=leg_terms)  # fmt: skip
    write_json(doc, args.output)
    return doc


def cmd_ik(args: argparse.Namespace) -> int:
    doc = _kinematics(args, args.poses, "poses", use_cases.inverse_kinematics)
    for block in ("conditions", "leg_terms"):
        if block in doc:
            note(doc[block]["note"])
    return 0


def cmd_fk(args: argparse.Namespace) -> int:
    doc = _kinematics(args, args.leg_lengths, "leg_lengths", use_cases.forward_kinematics)
    bad = [k for k, ok in enumerate(doc["converged"]) if not ok]
    if bad:
        raise DocumentError(
            args.leg_lengths,
            f"leg_lengths[{bad[0]}]",
            f"no pose of the model reaches these leg lengths (mm); {len(bad)} of {len(doc['converged'])} unreachable",
        )
    return 0


def _noise_from_args(args: argparse.Namespace) -> Noise | None:
    if args.position_sigma_mm is None and args.orientation_sigma_deg is None:
        return None
    return wrap(
        "arguments",
        Noise,
        args.position_sigma_mm if args.position_sigma_mm is not None else float("nan"),
        args.orientation_sigma_deg if args.orientation_sigma_deg is not None else float("nan"),
        args.leg_sigma_mm,
    )


def _pairs_from_arg(text: str, option: str = "--priors", cast=float, what: str = "group=sigma") -> dict:
    """``"platform_joints_mm=0.58,length_offsets_mm=0.3"`` -> {group: sigma} (``--materials``: {part: name})."""
    out = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        try:
            out[name.strip()] = cast(value.strip())
        except ValueError:
            raise DocumentError(option, "", f"expected {what} pairs, got {part!r}") from None
        if not sep:
            raise DocumentError(option, "", f"expected {what} pairs, got {part!r}")
    return out


def cmd_calibrate(args: argparse.Namespace) -> int:
    geometry = load_model(args.geometry) if args.geometry else None
    columns = wrap("--csv-columns", parse_column_map, args.csv_columns, "--csv-columns")
    sessions = [load_session(path, geometry, _noise_from_args(args), columns) for path in args.session]
    options = _options_from_args(args)
    n_samples = sum(s.n_samples for s in sessions)
    if sys.stderr.isatty() and n_samples > 2000:
        note(f"calibrating {n_samples} samples ({options.method}) ...")
    result = _calibrate_files(args.session, sessions, options)
    if args.validation:
        validation = load_session(args.validation)
        truth, truth_terms = load_truth(args.truth)
        _validation_note(result, validation)
        result = result.with_validation(
            wrap(args.validation, use_cases.validate, result, validation, truth, truth_terms)
        )
    write_json(result.to_dict(), args.output)
    if args.report:
        progress(f"rendering the report {args.report} (figures: seconds) ...")
        context = {"session": ", ".join(args.session), "metadata": sessions[0].metadata, "date": _now()}
        write_text(use_cases.report_html(result, None, context), args.report)
    for warning in result.warnings:
        note(f"warning: {warning}")
    rejected = int((result.weights == 0).sum())
    if result.conditions is not None:
        note(_terms_line(result))
    note(
        f"calibrated {n_samples} samples{f' of {len(sessions)} sessions' if len(sessions) > 1 else ''} "
        f"({options.method}): "
        f"{'converged' if result.converged else 'NOT converged'}, {rejected} of {result.weights.size} pose "
        f"components rejected, variance factor {result.variance_factor:.3g}"
        + (f" -> {args.output}" if args.output not in (None, "-") else "")
    )
    if result.accuracy is not None:
        note(accuracy_line(result.accuracy))
    if not result.usable:
        note("error: the calibration is not usable: " + "; ".join(result.quality.reasons))
        return EXIT_NOT_USABLE
    return 0


def _options_from_args(args: argparse.Namespace):
    """The :class:`factors.options.CalibrationOptions` of ``subcal calibrate``'s arguments (errors name the
    argument)."""
    from factors.options import CalibrationOptions

    prior = None if args.prior_sigma_mm is not None and args.prior_sigma_mm <= 0 else args.prior_sigma_mm
    return wrap(
        "arguments",
        CalibrationOptions.from_dict,
        {
            "method": args.method,
            "prior_sigma_mm": prior,
            "huber_k": args.huber_k,
            "scale_factors": args.scale_factors,
            "estimate_noise": not args.declared_noise,
            "quality_gate": not args.no_quality_gate,
            "terms": _terms_option(args.terms),
            "share_base_T_tracker": args.share_base_T_tracker,
            "required_accuracy_mm": args.required_accuracy_mm,
            "pitch_lead_mm": args.pitch_lead_mm,
            **({"priors": _pairs_from_arg(args.priors)} if args.priors else {}),
            **(
                {"materials": _pairs_from_arg(args.materials, "--materials", str, "part=material")}
                if args.materials
                else {}
            ),
        },
    )


def _calibrate_files(paths: list[str], sessions: list, options):
    """Calibrate the sessions; an error about ``sessions[k]`` is reported against file k."""
    try:
        return use_cases.calibrate(sessions[0] if len(sessions) == 1 else sessions, options)
    except InputError as exc:
        import re

        match = re.match(r"sessions\[(\d+)\]\.?(.*)", exc.field)
        if match and len(paths) > 1:  # sessions[j] in the message is file j too
            message = re.sub(
                r"sessions\[(\d+)\](\.)?", lambda m: paths[int(m.group(1))] + (": " if m.group(2) else ""), exc.message
            )
            raise DocumentError(paths[int(match.group(1))], match.group(2), message) from None
        raise DocumentError(paths[0] if len(paths) == 1 else ", ".join(paths), exc.field, exc.message) from None


def _terms_option(text: str | None) -> list[str] | str:
    """``--terms gravity,thermal`` (a list) or ``--terms auto``."""
    if text is not None and text.strip() == "auto":
        return "auto"
    return [t.strip() for t in text.split(",") if t.strip()] if text else []


def _terms_line(result) -> str:
    """One line on the condition terms: kept, dropped, and their tests."""
    c = result.conditions
    tests = ", ".join(
        f"{t.term} {'supported' if t.supported else 'not supported'} (LR {t.lr_statistic:.3g}, p = {t.p_value:.2g})"
        for t in c.tests
    )
    ref = f"reference {c.reference[0]:.1f} deg, {c.reference[1]:.1f} C"
    return f"condition terms: {', '.join(c.terms) or 'none kept'} ({ref}); tests: {tests}"


def _validation_note(result, session) -> None:
    """Say so when a model with condition terms is validated on a session without conditions."""
    terms = result.condition_terms
    if terms is not None and terms.terms and session.conditions is None:
        ref = terms.reference
        note(f"the validation session has no conditions: validated at the reference ({ref[0]:g} deg, {ref[1]:g} C)")


def cmd_validate(args: argparse.Namespace) -> int:
    doc = read_json(args.result)
    if isinstance(doc, dict) and "parameters" in doc:
        result = load_result(args.result)
    else:  # a bare Geometry: validate it against the session's nominal
        from factors.result.validation import validate_model

        model = load_model(args.result)
        session = load_session(args.validation)
        truth = load_model(args.truth) if args.truth else None
        validation = wrap(args.validation, validate_model, model, session.geometry, session, truth)
        return _emit_validation(validation, args)
    session = load_session(args.validation)
    truth, truth_terms = load_truth(args.truth)
    _validation_note(result, session)
    if args.reregister:
        result = wrap(args.validation, use_cases.reregistered, result, session, None, args.estimate_target)
    validation = wrap(
        args.validation, use_cases.validate, result, session, truth, truth_terms, args.in_sample, "samples"
    )
    return _emit_validation(validation, args)


def _emit_validation(validation, args: argparse.Namespace) -> int:
    """A short summary on stdout; the full document with ``--json`` (stdout) or ``-o FILE``."""
    from app.cli.output import validation_summary

    if args.json:
        write_json(validation.to_dict(), "-")
    else:
        print(validation_summary(validation))
    if args.output not in (None, "-"):
        write_json(validation.to_dict(), args.output)
        note(f"validation document -> {args.output}")
    return 0


def cmd_register(args: argparse.Namespace) -> int:
    result = load_result(args.result)
    session = load_session(args.session)
    fit = wrap(args.session, use_cases.reregister, result, session, args.estimate_target)
    out = use_cases.reregistered(result, session, fit)
    write_json(out.to_dict(), args.output)
    note(
        f"re-registered the tracker on {session.n_samples} samples: leg RMS {fit.leg_rms_before_mm:.3g} mm with "
        f"the old registration, {fit.leg_rms_after_mm:.3g} mm with the new one ({fit.rejected_components} "
        "components rejected)" + (f" -> {args.output}" if args.output not in (None, "-") else "")
    )
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    result = load_result(args.result)
    previous = load_result(args.previous) if args.previous else None
    progress(f"rendering the report of {args.result} (figures: seconds) ...")
    html = wrap(
        args.previous or args.result, use_cases.report_html, result, previous, {"session": args.result, "date": _now()}
    )
    write_text(html, args.output)
    note(
        f"report of {args.result}"
        + (f" with drift against {args.previous}" if args.previous else "")
        + _written(args.output)
    )
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    a, b = load_result(args.a), load_result(args.b)
    try:
        doc = use_cases.drift(a, b, args.threshold_mm, args.threshold_deg)
    except InputError as exc:
        raise DocumentError(f"{args.a}, {args.b}", "", exc.message) from None
    write_json(doc, args.output)
    note(doc["verdict"])
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from app.services.export import export_model, terms_header

    result = load_result(args.result)
    pose = None
    if args.reference_pose:
        pose = wrap("--reference-pose", pose_from_text, args.reference_pose, "reference_pose")
    text, _ = wrap("--reference-pose" if pose else "--format", export_model, result, args.format, pose)
    write_text(text, args.output)
    if terms_header(result) and args.format in ("json", "csv"):
        note(f"condition terms {terms_header(result)}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    # The benchmarks are not part of the product: run them as their own module.
    command = [sys.executable, "-m", "benchmarks", *args.bench_args]
    sys.stdout.flush()
    os.execv(sys.executable, command)
    return 1  # pragma: no cover


def cmd_serve(args: argparse.Namespace) -> int:
    from app.cli.serve import serve

    return serve(args.host, args.port)


def cmd_worker(args: argparse.Namespace) -> int:
    from app.cli.serve import run_worker

    return run_worker()
