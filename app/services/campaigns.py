"""The live-campaign document, shared by the REST service and the CLI (docs/live-campaign.md).

A campaign is one JSON document: its ``plan`` (targets, ``max_poses``, ``batch``), ``frame``,
declared ``noise``, optional ``conditions``, calibration ``options``, the first design
(``planned``), every ``sample`` measured so far (as in a Session), the last solution
(``state``, to start the next update from), the ``history`` of the predicted accuracy and
the last ``answer``. Each function takes the document and returns a new one; nothing
here touches storage, so a restart loses nothing that was stored.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from factors.live.campaign import CampaignPlan, CampaignStep, campaign_step, first_poses
from factors.live.next_pose import campaign_candidates
from factors.options import CalibrationOptions
from factors.problem.core import State
from factors.solve.checks import check_workspace
from kinematics.conditions import parse_conditions
from kinematics.errors import InputError, unknown_fields
from kinematics.geometry import Geometry
from kinematics.limits import check_stroke
from kinematics.rotations import poses_deg_to_rad
from kinematics.session import Noise, Session

PLAN_FIELDS = ("target_position_mm", "target_orientation_deg", "max_poses", "batch")
CREATE_FIELDS = (*PLAN_FIELDS, "frame", "noise", "conditions", "options")


def start(geometry: Geometry, body: dict[str, Any], options: dict[str, Any] | None = None) -> dict[str, Any]:
    """A new campaign document from a create body (mm, deg) and its first answer.

    Args:
        geometry: the actuator's nominal geometry (its declared stroke and workspace bound every pose).
        body: ``target_position_mm`` and/or ``target_orientation_deg``, ``max_poses``, ``batch``, ``frame``,
            ``noise``, optional ``conditions``.
        options: the calibration options as JSON (the service's: the actuator's priors filled in).

    Raises:
        InputError: naming the field.
    """
    if not isinstance(body, dict):
        raise InputError("", "expected a campaign object {target_position_mm, noise, ...}")
    extra = set(body) - set(CREATE_FIELDS)
    if extra:
        raise InputError("", unknown_fields(extra, CREATE_FIELDS))
    plan = CampaignPlan(**{k: body[k] for k in PLAN_FIELDS if k in body and body[k] is not None})
    frame = body.get("frame", "base")
    if frame not in ("base", "tracker"):
        raise InputError("frame", f'expected "base" or "tracker", got {frame!r}')
    if "noise" not in body:
        raise InputError("noise", "required: the declared 1-sigma noise {position_mm, orientation_deg} (mm, deg)")
    noise = Noise.from_dict(body["noise"])
    chosen = _options(options if options is not None else body.get("options"))
    doc = {
        "plan": {k: getattr(plan, k) for k in PLAN_FIELDS},
        "frame": frame,
        "noise": noise.to_dict(),
        "options": chosen.model_dump(mode="json"),
        "samples": [],
        "state": None,
        "history": [],
    }
    if body.get("conditions") is not None:
        parse_conditions(body["conditions"], "conditions")  # checked now, stored as given
        doc["conditions"] = body["conditions"]
    step = first_poses(plan, geometry, noise, chosen, frame, campaign_candidates(geometry))
    doc["planned"] = step.summary()["next_poses"]
    return _answered(doc, step)


def add(doc: dict[str, Any], geometry: Geometry, samples: Any) -> dict[str, Any]:
    """The document after ``samples`` (a list of ``{"leg_lengths", "pose"}``, mm and deg) and the new answer.

    Raises:
        InputError: naming ``samples[k]`` and the field, before anything changes: malformed values, legs outside
            the declared stroke, poses outside the declared workspace, more than ``max_poses``.
    """
    if not isinstance(samples, list) or not samples:
        raise InputError("samples", "expected a non-empty list of {leg_lengths: [6] mm, pose: [x,y,z,roll,pitch,yaw]}")
    posted = _session(doc, geometry, samples)
    check_stroke(geometry, posted.leg_lengths, "samples", measured=True)
    if doc["frame"] == "base":
        check_workspace(geometry, posted.poses, "samples")
    n_before, limit = len(doc["samples"]), doc["plan"]["max_poses"]
    if n_before + len(samples) > limit:
        raise InputError("samples", f"{n_before} measured and {len(samples)} posted exceed max_poses = {limit}")
    # a new document: the lists that change are new, the rest (the stored samples among them) shared, not copied
    new = {**doc, "samples": [*doc["samples"], *posted.to_dict()["samples"]], "history": list(doc["history"])}
    session = _session(new, geometry, new["samples"])
    plan = CampaignPlan(**new["plan"])
    planned = poses_deg_to_rad(np.array(doc["planned"], float).reshape(-1, 6))
    try:
        step = campaign_step(
            plan,
            session,
            _options(new["options"]),
            _state(doc["state"]),
            campaign_candidates(geometry),
            planned,
            doc.get("asked", []),
            n_before,
        )
    except np.linalg.LinAlgError:
        raise InputError(
            "samples",
            "with these samples the estimate is singular (legs and poses that no machine of "
            "this geometry relates): check units (mm, deg) and the frame",
        ) from None
    if step.estimate is not None:
        new["state"] = _state_doc(step.estimate.state)
    new["asked"] = [*doc.get("asked", []), *step.set_aside]
    return _answered(new, step)


def start_document(geometry: dict, body: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """:func:`start` on a stored actuator's geometry document (what the service's worker pool runs)."""
    return start(Geometry.from_dict(geometry, "actuator.geometry"), body, options)


def add_document(doc: dict[str, Any], geometry: dict, samples: Any) -> dict[str, Any]:
    """:func:`add` on a stored actuator's geometry document (what the service's worker pool runs)."""
    return add(doc, Geometry.from_dict(geometry, "actuator.geometry"), samples)


def session_of(doc: dict[str, Any], geometry: Geometry) -> Session:
    """The campaign's samples as a Session (what ``finish`` stores and calibrates).

    Raises:
        InputError: when nothing was measured.
    """
    if not doc["samples"]:
        raise InputError("samples", "nothing measured yet: post measurements before finishing")
    return _session(doc, geometry, doc["samples"])


def check_enough_samples(session: Session, options: CalibrationOptions | dict[str, Any]) -> None:
    """Refuse to finish with fewer samples than the calibration needs (its free unknowns and the redundancy rule).

    Raises:
        InputError: naming ``samples``, how many there are and how many more are needed.
    """
    from factors.solve.pipeline import build_problem

    options = options if isinstance(options, CalibrationOptions) else CalibrationOptions(**options)
    needed = build_problem(session, options).required_samples
    if session.n_samples < needed:
        raise InputError(
            "samples",
            f"{session.n_samples} samples measured, a calibration needs at least {needed}: "
            f"measure {needed - session.n_samples} more (the next_poses) before finishing",
        )


def options_of(doc: dict[str, Any]) -> CalibrationOptions:
    """The campaign's calibration options."""
    return CalibrationOptions(**doc["options"])


def with_target(options: dict[str, Any], doc: dict[str, Any]) -> dict[str, Any]:
    """The finished campaign's calibration options (JSON form): its position target as the required accuracy
    where neither the options nor the actuator declare one, so that the Result says "meets" or "does not meet"
    the target (finishing early included) as it does for an actuator's requirement."""
    target = doc["plan"].get("target_position_mm")
    if options.get("required_accuracy_mm") is None and target is not None:
        return {**options, "required_accuracy_mm": target}
    return options


def _options(value: Any) -> CalibrationOptions:
    options = value if isinstance(value, CalibrationOptions) else CalibrationOptions(**(value or {}))
    if options.terms or options.scale_factors:
        raise InputError(
            "options.terms",
            "a live campaign estimates the static parameters: calibrate the finished "
            "session (or several) with condition terms or scale factors afterwards",
        )
    return options


def _session(doc: dict[str, Any], geometry: Geometry, samples: list) -> Session:
    body = {"noise": doc["noise"], "samples": samples, "frame": doc["frame"]}
    if doc.get("conditions") is not None:
        body["conditions"] = doc["conditions"]
    return Session.from_dict(body, default_geometry=geometry)


def _answered(doc: dict[str, Any], step: CampaignStep) -> dict[str, Any]:
    answer = step.summary()
    doc["answer"] = answer
    if step.n_samples:
        doc["history"].append(
            {k: answer[k] for k in ("n_samples", "predicted_position_mm", "predicted_orientation_deg", "done")}
        )
    return doc


def _state_doc(state: State) -> dict[str, Any]:
    return {"theta": state.theta.tolist(), "poses": [p.matrix().tolist() for p in state.poses]}


def _state(doc: dict[str, Any] | None) -> State | None:
    if doc is None:
        return None
    return State(np.array(doc["theta"], float), tuple(gtsam.Pose3(np.array(m, float)) for m in doc["poses"]))
