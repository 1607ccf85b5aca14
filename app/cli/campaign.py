"""``subcal campaign``: a live campaign over files (docs/live-campaign.md).

The campaign file is the service's campaign document with the nominal ``geometry`` and the
``samples`` measured so far (as posted, mm and deg) beside it: ``start`` writes it, ``add``
reads measured samples and rewrites it, ``next``
prints the poses to measure, ``finish`` writes the Session and its calibration Result,
and ``run --simulate TRUTH`` closes the loop with the simulator.
"""

from __future__ import annotations

import argparse
import sys

from app.cli.files import DocumentError, load_model, load_simulated_machine, note, read_json, wrap, write_json
from app.cli.simulate import noise_for_level_checked
from app.services import campaigns
from kinematics.errors import InputError
from kinematics.geometry import Geometry, get_preset


def cmd_campaign(args: argparse.Namespace) -> int:
    """``subcal campaign ...`` (module docstring)."""
    return {"start": _start, "add": _add, "next": _next, "finish": _finish, "run": _run}[args.action](args)


def _geometry(args) -> Geometry:
    return load_model(args.model) if args.model else wrap("--preset", get_preset, args.preset, "preset").geometry


def _declared_noise(args) -> dict:
    """The declared noise as REST takes it (1 sigma, mm and deg): ``--position-sigma-mm`` and
    ``--orientation-sigma-deg`` when given (both), else the paper's ``--noise-level``."""
    given = (args.position_sigma_mm, args.orientation_sigma_deg)
    if any(v is not None for v in given):
        if any(v is None for v in given):
            raise DocumentError("--position-sigma-mm", "", "give --orientation-sigma-deg with it (1 sigma, deg)")
        return {"position_mm": args.position_sigma_mm, "orientation_deg": args.orientation_sigma_deg}
    return noise_for_level_checked(args.noise_level, args.sigma_reading).to_dict()


def _started(args) -> dict:
    geometry = _geometry(args)
    body = {
        "target_position_mm": args.target_position_mm,
        "target_orientation_deg": args.target_orientation_deg,
        "max_poses": args.max_poses,
        "batch": args.batch,
        "frame": args.frame,
        "noise": _declared_noise(args),
    }
    try:
        doc = campaigns.start(geometry, {k: v for k, v in body.items() if v is not None})
    except InputError as exc:
        raise DocumentError(f"--{exc.field.replace('_', '-')}", "", exc.message) from None
    return {**doc, "geometry": geometry.to_dict(), "samples": []}


def _start(args) -> int:
    doc = _started(args)
    write_json(doc, args.output)
    write_json(doc["answer"], "-")
    note(f"campaign started: measure the {len(doc['answer']['next_poses'])} poses of next_poses")
    return 0


def _load(path: str) -> tuple[dict, Geometry, campaigns.Measured]:
    """The campaign file, its geometry and its samples parsed."""
    doc = read_json(path)
    if not isinstance(doc, dict) or "plan" not in doc or "geometry" not in doc:
        raise DocumentError(path, "", "not a campaign file (written by subcal campaign start)")
    geometry = wrap(path, Geometry.from_dict, doc["geometry"], "geometry")
    samples = doc.get("samples") or []
    doc.setdefault("n_samples", len(samples))  # a file written before the count was kept
    return doc, geometry, wrap(path, campaigns.measured_of, doc, geometry, [samples] if samples else [])


def _add(args) -> int:
    doc, geometry, measured = _load(args.campaign)
    samples = read_json(args.samples)
    samples = samples.get("samples") if isinstance(samples, dict) else samples
    doc, _ = wrap(args.samples, campaigns.add, doc, geometry, measured, samples)
    doc["samples"] = [*doc.get("samples", []), *samples]
    write_json(doc, args.campaign)
    write_json(doc["answer"], "-")
    _progress(doc["answer"])
    return 0


def _next(args) -> int:
    doc, _, _ = _load(args.campaign)
    write_json({"poses": doc["answer"]["next_poses"]}, args.output)
    return 0


def _finish(args) -> int:
    from factors.solve.pipeline import calibrate

    doc, geometry, measured = _load(args.campaign)
    session = wrap(args.campaign, campaigns.session_of, doc, geometry, measured)
    write_json(session.to_dict(), args.session)
    result = calibrate(session, _finish_options(doc))
    write_json(result.to_dict(), args.output)
    note(f"{session.n_samples} samples written to {args.session}; calibrated")
    _final_verdict(result, doc["answer"])
    return 0


def _finish_options(doc: dict):
    from factors.options import CalibrationOptions

    return CalibrationOptions(**campaigns.with_target(campaigns.options_of(doc).model_dump(mode="json"), doc))


def _final_verdict(result, answer: dict) -> None:
    """The finished calibration's verdict on stderr: usable, its predicted accuracy against the target, and the
    live campaign's last word beside it (they may differ: the batch pipeline is the one to trust)."""
    from dataclasses import replace

    from app.cli.output import accuracy_line

    if result.accuracy is not None:  # the target's verdict follows on its own line: not twice
        note(accuracy_line(replace(result.accuracy, requirement=None)))
    requirement = result.accuracy.requirement if result.accuracy is not None else None
    if requirement is not None:
        reached = {True: "target reached", False: "TARGET MISSED", None: "target unchecked"}[requirement["meets"]]
        predicted = result.accuracy.predicted_position_mm
        figure = "-" if predicted is None else f"{predicted:.3g}"
        required = requirement["required_position_mm"]
        note(f"{reached}: {figure} vs {required:g} mm (predicted by the finished calibration)")
    if not answer.get("done"):
        note(f"finished before the campaign was done: {answer.get('reason', '')}")
    if not result.usable:
        note("NOT USABLE: " + "; ".join(result.quality.reasons if result.quality else ()))


def _run(args) -> int:
    from factors.live.plan import CampaignPlan
    from factors.live.simulation import run_simulated_campaign
    from factors.solve.pipeline import calibrate

    geometry = _geometry(args)
    truth, actuators = load_simulated_machine(args.simulate)
    body = _started(args)
    plan = CampaignPlan.from_dict(body["plan"], "plan")
    noise = noise_for_level_checked(args.noise_level, args.sigma_reading)
    run = run_simulated_campaign(
        plan,
        geometry,
        noise,
        truth=truth,
        true_noise_factor=args.true_noise_factor,
        impulse_probability=args.impulses,
        seed=args.seed,
        on_step=lambda s: _progress(s.summary()),
        actuators=actuators,
    )
    if args.output:
        write_json({"session": run.session.to_dict(), "answers": [s.summary() for s in run.steps]}, args.output)
    last = run.steps[-1].summary()
    if args.result:
        result = calibrate(run.session, _finish_options(body))
        write_json(result.to_dict(), args.result)
        _final_verdict(result, last)
    write_json(last, "-")
    return 0


def _progress(answer: dict) -> None:
    predicted = answer["predicted_position_mm"]
    figure = "not predicted yet" if predicted is None else f"predicted {predicted:.4f} mm"
    flagged = f"; measure again: samples {[o['index'] for o in answer['outliers']]}" if answer["outliers"] else ""
    print(f"subcal: {answer['n_samples']} samples, {figure}: {answer['reason']}{flagged}", file=sys.stderr)
