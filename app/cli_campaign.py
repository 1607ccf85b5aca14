"""``subcal campaign``: a live campaign over files (docs/live-campaign.md).

The campaign file is the service's campaign document with the nominal ``geometry``
beside it: ``start`` writes it, ``add`` reads measured samples and rewrites it, ``next``
prints the poses to measure, ``finish`` writes the Session and its calibration Result,
and ``run --simulate TRUTH`` closes the loop with the simulator.
"""

from __future__ import annotations

import argparse
import sys

from app import campaigns
from app.cli_files import DocumentError, load_model, note, read_json, wrap, write_json
from app.cli_simulate import noise_for_level_checked
from kinematics.errors import InputError
from kinematics.geometry import Geometry, get_preset


def add_campaign_parser(sub, fn) -> None:
    """``subcal campaign start|add|next|finish|run``."""
    p = sub.add_parser("campaign", help="a live campaign: the next poses until the target accuracy is reached")
    actions = p.add_subparsers(dest="action", required=True)
    start = actions.add_parser("start", help="start a campaign file; prints the first poses")
    run = actions.add_parser("run", help="close the loop with the simulator (--simulate TRUTH)")
    for q in (start, run):
        q.add_argument("--preset", default="paper", help="the nominal geometry (or --model)")
        q.add_argument("--model", help="Geometry or Result file, or a preset name (overrides --preset)")
        q.add_argument("--target-position-mm", type=float, help="predicted mean position command error to reach")
        q.add_argument("--target-orientation-deg", type=float, help="... orientation, deg")
        q.add_argument("--max-poses", type=int, default=200)
        q.add_argument("--batch", type=int, default=4, help="poses suggested per step")
        q.add_argument("--noise-level", choices=("high", "low", "mid"), default="mid", help="the declared noise")
        q.add_argument("--sigma-reading", type=int, choices=(3, 1), default=3)
        q.add_argument("--frame", choices=("base", "tracker"), default="base")
        q.add_argument("-o", "--output", required=q is start, help="the campaign file to write")
    run.add_argument(
        "--simulate",
        required=True,
        metavar="TRUTH",
        help="the true machine: a Geometry, Result or truth file, or 'random' (seeded parameters, +-1 mm)",
    )
    run.add_argument("--true-noise-factor", type=float, default=1.0, help="true noise / declared")
    run.add_argument("--impulses", type=float, default=0.0, help="probability per pose of a 5-sigma reading")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--result", help="also finish: write the batch calibration's Result here")
    add = actions.add_parser("add", help="add measured samples (a Session or {samples: [...]}); prints the answer")
    add.add_argument("campaign")
    add.add_argument("samples")
    nxt = actions.add_parser("next", help='print the poses to measure next ({"poses": [...]}, mm and deg)')
    nxt.add_argument("campaign")
    nxt.add_argument("-o", "--output", default="-")
    finish = actions.add_parser("finish", help="write the Session and calibrate it")
    finish.add_argument("campaign")
    finish.add_argument("--session", required=True, help="the Session file to write")
    finish.add_argument("-o", "--output", default="-", help="the Result")
    p.set_defaults(fn=fn)


def cmd_campaign(args: argparse.Namespace) -> int:
    """``subcal campaign ...`` (module docstring)."""
    return {"start": _start, "add": _add, "next": _next, "finish": _finish, "run": _run}[args.action](args)


def _geometry(args) -> Geometry:
    return load_model(args.model) if args.model else wrap("--preset", get_preset, args.preset, "preset").geometry


def _started(args) -> dict:
    geometry = _geometry(args)
    body = {
        "target_position_mm": args.target_position_mm,
        "target_orientation_deg": args.target_orientation_deg,
        "max_poses": args.max_poses,
        "batch": args.batch,
        "frame": args.frame,
        "noise": noise_for_level_checked(args.noise_level, args.sigma_reading).to_dict(),
    }
    try:
        doc = campaigns.start(geometry, {k: v for k, v in body.items() if v is not None})
    except InputError as exc:
        raise DocumentError(f"--{exc.field.replace('_', '-')}", "", exc.message) from None
    return {**doc, "geometry": geometry.to_dict()}


def _start(args) -> int:
    doc = _started(args)
    write_json(doc, args.output)
    write_json(doc["answer"], "-")
    note(f"campaign started: measure the {len(doc['answer']['next_poses'])} poses of next_poses")
    return 0


def _load(path: str) -> tuple[dict, Geometry]:
    doc = read_json(path)
    if not isinstance(doc, dict) or "plan" not in doc or "geometry" not in doc:
        raise DocumentError(path, "", "not a campaign file (written by subcal campaign start)")
    return doc, wrap(path, Geometry.from_dict, doc["geometry"], "geometry")


def _add(args) -> int:
    doc, geometry = _load(args.campaign)
    samples = read_json(args.samples)
    samples = samples.get("samples") if isinstance(samples, dict) else samples
    doc = wrap(args.samples, campaigns.add, doc, geometry, samples)
    write_json(doc, args.campaign)
    write_json(doc["answer"], "-")
    _progress(doc["answer"])
    return 0


def _next(args) -> int:
    doc, _ = _load(args.campaign)
    write_json({"poses": doc["answer"]["next_poses"]}, args.output)
    return 0


def _finish(args) -> int:
    from factors.solver import calibrate

    doc, geometry = _load(args.campaign)
    session = wrap(args.campaign, campaigns.session_of, doc, geometry)
    write_json(session.to_dict(), args.session)
    result = calibrate(session, campaigns.options_of(doc))
    write_json(result.to_dict(), args.output)
    note(f"{session.n_samples} samples written to {args.session}; calibrated")
    return 0


def _run(args) -> int:
    from factors.live_campaign import CampaignPlan
    from factors.live_simulation import run_simulated_campaign
    from factors.solver import calibrate

    geometry = _geometry(args)
    truth = None if args.simulate == "random" else load_model(args.simulate)
    body = _started(args)
    plan = CampaignPlan(**body["plan"])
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
    )
    if args.output:
        write_json({"session": run.session.to_dict(), "answers": [s.summary() for s in run.steps]}, args.output)
    if args.result:
        write_json(calibrate(run.session, campaigns.options_of(body)).to_dict(), args.result)
    write_json(run.steps[-1].summary(), "-")
    return 0


def _progress(answer: dict) -> None:
    predicted = answer["predicted_position_mm"]
    figure = "not predicted yet" if predicted is None else f"predicted {predicted:.4f} mm"
    flagged = f"; measure again: samples {[o['index'] for o in answer['outliers']]}" if answer["outliers"] else ""
    print(f"subcal: {answer['n_samples']} samples, {figure}: {answer['reason']}{flagged}", file=sys.stderr)
