"""``subcal simulate``: simulated sessions of the accuracy protocol, one machine across conditions.

With ``--conditions 20:15,45:5,...`` (elevation deg : temperature C per session) it writes one
session per condition, ``STEM-1.json``, ``STEM-2.json``, ... for ``-o STEM.json``, and the
held-out sessions (``--held-out-conditions``) to ``--validation``'s stem the same way
(docs/conditions.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.files import DocumentError, note, read_json, wrap, write_json
from app.core.formats import rows_from_doc
from kinematics.errors import InputError
from kinematics.geometry import get_preset
from kinematics.rotations import poses_deg_to_rad
from kinematics.simulate import simulate_campaign


def truth_document(campaign, scale: float, seed: int) -> dict[str, Any]:
    """The ``--truth`` file of a simulated campaign: true parameters and geometry (mm)."""
    from kinematics.geometry import PARAMETER_NAMES
    from kinematics.rotations import poses_rad_to_deg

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


def cmd_simulate(args: argparse.Namespace) -> int:
    """The ``simulate`` command (module docstring)."""
    if args.conditions:
        return _simulate_conditions(args)
    preset = wrap("--preset", get_preset, args.preset, "preset")
    noise = wrap("--noise-level", noise_for_level_checked, args.noise_level, args.sigma_reading)
    poses = None
    if args.poses:
        poses = poses_deg_to_rad(wrap(args.poses, rows_from_doc, read_json(args.poses), "poses"))
    try:
        campaign = simulate_campaign(
            preset.geometry,
            preset.workspace,
            noise,
            n_samples=args.samples,
            n_validation=args.validation_samples,
            scale=args.scale,
            seed=args.seed,
            impulse_probability=args.impulse_probability,
            calibration_poses=poses,
            true_parameters=_truth_parameters(args.truth_in),
        )
    except ValueError as exc:
        raise DocumentError("arguments", "", str(exc)) from None
    meta = {"preset": preset.name, "noise_level": args.noise_level, "sigma_reading": args.sigma_reading}
    sessions = (campaign.session, campaign.validation)
    if args.actuator_errors:
        errors = _actuator_errors(args.actuator_errors, args.seed)
        sessions = tuple(with_actuator_errors(s, campaign.truth, errors) for s in sessions)
        meta["actuator_errors"] = [e.to_dict() for e in errors]
    frame = _tracker_frame(args)
    for session, path in zip(sessions, (args.output, args.validation), strict=True):
        if path:
            doc = (frame(session) if frame else session).to_dict()
            doc["geometry"] = {"preset": preset.name}
            doc["metadata"].update(meta)
            write_json(doc, path)
    if args.truth:
        write_json(truth_document(campaign, args.scale, args.seed), args.truth)
    note(
        f"simulated {campaign.session.n_samples} samples of the {preset.name!r} preset (scale {args.scale:g}, "
        f"{args.noise_level} noise, seed {args.seed}{', tracker frame' if frame else ''})"
        + (f" -> {args.output}" if args.output not in (None, "-") else "")
    )
    return 0


def _actuator_errors(path: str, seed: int):
    """The ``actuator_errors`` of a truth file (refused naming the entry's field; pitch phases of ``seed``)."""
    from kinematics.simulate_leg_errors import parse_actuator_errors

    doc = read_json(path)
    value = doc.get("actuator_errors") if isinstance(doc, dict) else None
    errors = wrap(path, parse_actuator_errors, value, "actuator_errors", seed)
    if not errors:
        raise DocumentError(path, "actuator_errors", 'expected a list of {"kind", "size"} objects')
    return errors


def with_actuator_errors(session, truth, errors):
    """``session`` (commands and measured poses of ``truth``) as measured on ``truth`` with actuator ``errors``:
    the same commands, sent in sample order, reach other poses; the measurement noise stays as drawn."""
    from dataclasses import replace

    from kinematics.forward import forward_kinematics
    from kinematics.simulate_leg_errors import actuated

    ideal = forward_kinematics(truth, session.leg_lengths, initial=session.poses)
    erring = forward_kinematics(truth, actuated(errors, session.leg_lengths, truth), initial=ideal.poses)
    if not (ideal.converged.all() and erring.converged.all()):
        raise DocumentError("arguments", "--actuator-errors", "the machine reaches no pose for some commands")
    return replace(session, poses=session.poses + (erring.poses - ideal.poses))


def noise_for_level_checked(level: str, reading: int):
    """The paper's noise level as 1-sigma noise (InputError for a bad level)."""
    from kinematics.simulate import noise_for_level

    try:
        return noise_for_level(level, reading)
    except ValueError as exc:
        raise InputError("--noise-level", str(exc)) from None


def _truth_parameters(path: str | None):
    if not path:
        return None
    import numpy as np

    doc = read_json(path)
    try:
        return np.array([p["value"] for p in doc["parameters"]], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise DocumentError(path, "parameters", "not a truth file (write one with subcal simulate --truth)") from None


def _tracker_frame(args: argparse.Namespace):
    """A function mapping a base-frame session to the tracker's view of it, or None."""
    if not args.tracker_pose:
        return None
    from dataclasses import replace

    from kinematics.transforms import invert, matrix_pose, pose_matrix

    def pose(text: str, option: str):
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) != 6:
            raise DocumentError(option, "", "expected x,y,z,roll,pitch,yaw in mm and deg")
        return pose_matrix(poses_deg_to_rad(values))

    X, Y = pose(args.tracker_pose, "--tracker-pose"), pose(args.target_pose, "--target-pose")
    return lambda s: replace(s, poses=matrix_pose(invert(X) @ pose_matrix(s.poses) @ Y), frame="tracker")


def parse_condition_list(text: str, option: str) -> list[tuple[float, float]]:
    """``"20:15,45:5"`` -> [(20.0, 15.0), (45.0, 5.0)] (elevation deg, temperature C), checked."""
    from kinematics.conditions import parse_conditions

    out = []
    for k, part in enumerate(text.split(",")):
        el, sep, t = part.partition(":")
        try:
            doc = {"elevation_deg": float(el), "temperature_c": float(t)}
        except ValueError:
            doc = None
        if not sep or doc is None:
            raise DocumentError(option, f"[{k}]", f"expected elevation_deg:temperature_c, got {part!r}")
        out.append(tuple(wrap(option, parse_conditions, doc, f"[{k}]")))
    return out


def numbered(path: str, k: int) -> str:
    """``runs/day.json`` -> ``runs/day-{k}.json`` (k from 1)."""
    p = Path(path)
    suffix = p.suffix or ".json"
    return str(p.with_name(f"{p.stem if p.suffix else p.name}-{k}{suffix}"))


def _simulate_conditions(args: argparse.Namespace) -> int:
    from kinematics.simulate_conditions import simulate_conditions_campaign

    if args.output in (None, "-"):
        raise DocumentError(
            "-o", "", "with --conditions give a file stem: -o campaign.json writes campaign-1.json, ..."
        )
    preset = wrap("--preset", get_preset, args.preset, "preset")
    noise = wrap("--noise-level", noise_for_level_checked, args.noise_level, args.sigma_reading)
    conditions = parse_condition_list(args.conditions, "--conditions")
    held_out = parse_condition_list(args.held_out_conditions, "--held-out-conditions")
    terms = [t for t in args.true_terms.split(",") if t] if args.true_terms else []
    unknown = set(terms) - {"gravity", "thermal"}
    if unknown:
        raise DocumentError("--true-terms", "", f"unknown terms {sorted(unknown)}; known gravity, thermal")
    try:
        c = simulate_conditions_campaign(
            preset.geometry,
            preset.workspace,
            noise,
            conditions,
            n_samples=args.samples,
            n_validation=args.validation_samples,
            held_out_conditions=held_out,
            seed=args.seed,
            terms=terms,
            impulse_probability=args.impulse_probability,
            scale=args.scale,
            true_parameters=_truth_parameters(args.truth_in),
            true_terms=_truth_terms(args.truth_in),
        )
    except ValueError as exc:
        raise DocumentError("arguments", "", str(exc)) from None
    meta = {"preset": preset.name, "noise_level": args.noise_level, "sigma_reading": args.sigma_reading}
    written = []
    for sessions, stem in ((c.sessions, args.output), (c.held_out, args.validation)):
        for k, session in enumerate(sessions if stem else [], start=1):
            doc = session.to_dict()
            doc["geometry"] = {"preset": preset.name}
            doc["metadata"].update(meta)
            write_json(doc, numbered(stem, k))
            written.append(numbered(stem, k))
    if args.truth:
        truth = {
            "geometry": c.truth.to_dict(),
            "parameters": _parameter_list(c.true_parameters),
            "condition_terms": c.true_terms.to_dict(),
            "seed": args.seed,
        }
        write_json(truth, args.truth)
    note(
        f"simulated {len(conditions)} sessions of {args.samples} samples of one {preset.name!r} machine at "
        f"{args.conditions} (deg:C), true terms {', '.join(terms) or 'none'} -> {', '.join(written)}"
    )
    return 0


def _truth_terms(path: str | None):
    """The condition terms of a ``--truth`` file written with ``--conditions`` (None otherwise)."""
    if not path:
        return None
    from kinematics.conditions import ConditionTerms

    doc = read_json(path)
    block = doc.get("condition_terms") if isinstance(doc, dict) else None
    return None if block is None else wrap(path, ConditionTerms.from_dict, block, "condition_terms")


def _parameter_list(theta) -> list[dict[str, Any]]:
    from kinematics.geometry import PARAMETER_NAMES

    return [{"name": n, "value": float(v)} for n, v in zip(PARAMETER_NAMES, theta, strict=True)]
