"""The live-campaign document, shared by the REST service and the CLI (docs/live-campaign.md).

A campaign is one JSON document: its ``plan`` (targets, ``max_poses``, ``batch``), ``frame``,
declared ``noise``, optional ``conditions``, calibration ``options``, the first design
(``planned``), ``n_samples`` measured so far, the last solution (``state``, to start the next
update from), the ``history`` of the predicted accuracy and the last ``answer``. The samples
themselves are kept beside it, one :class:`Batch` per post (the service: a row each; the CLI's
file: a ``samples`` list), and reach an update already parsed (:class:`Measured`), so that a
post parses and stores what it adds, never the samples before it. Each function takes the
document and returns a new one; nothing here touches storage, so a restart loses nothing
that was stored.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np

from factors.live.campaign import CampaignStep, campaign_step, first_poses
from factors.live.next_pose import campaign_candidates
from factors.live.plan import CampaignPlan
from factors.options import CalibrationOptions
from factors.problem.core import State
from factors.solve.checks import check_workspace
from kinematics.conditions import parse_conditions
from kinematics.errors import InputError, unknown_fields
from kinematics.geometry import Geometry
from kinematics.limits import check_stroke
from kinematics.rotations import poses_deg_to_rad
from kinematics.session import Noise, Session

if TYPE_CHECKING:
    from app.services.stored_sessions import PreparedSession

PLAN_FIELDS = tuple(CampaignPlan.model_fields)  # targets, max_poses, batch: factors.live.plan
CREATE_FIELDS = (*PLAN_FIELDS, "frame", "noise", "conditions", "options")
SAMPLE_JSON_BYTES = 280  # a sample in a Session document's JSON text
ROW = 14  # a parsed sample: 6 legs (mm), x y z (mm), roll pitch yaw (rad), elevation (deg), temperature (C)
MISSING_CONDITIONS = (
    "missing: give conditions for every sample, or once for the session ({elevation_deg, temperature_c})"
)


@dataclass(frozen=True, kw_only=True)
class Measured:
    """A campaign's samples, parsed and checked.

    Attributes:
        legs: (N, 6) leg lengths, mm.
        poses: (N, 6) poses, mm and rad.
        conditions: (N, 2) ``[elevation_deg, temperature_c]``, or None when the campaign's samples carry none.
    """

    legs: np.ndarray
    poses: np.ndarray
    conditions: np.ndarray | None

    @property
    def n(self) -> int:
        """Number of samples N."""
        return int(self.legs.shape[0])

    @classmethod
    def of(cls, session: Session) -> Measured:
        """The parsed samples of a Session."""
        return cls(legs=session.leg_lengths, poses=session.poses, conditions=session.conditions)

    def to_bytes(self) -> bytes:
        """(N, 14) little-endian float64 rows (legs, pose, conditions NaN when none): what a batch row stores."""
        conditions = np.full((self.n, 2), np.nan) if self.conditions is None else self.conditions
        return np.hstack([self.legs, self.poses, conditions]).astype("<f8").tobytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> Measured:
        """The inverse of :meth:`to_bytes`."""
        rows = np.frombuffer(data, "<f8").reshape(-1, ROW)
        conditions = None if np.isnan(rows[:, 12:]).all() else rows[:, 12:].copy()
        return cls(legs=rows[:, :6].copy(), poses=rows[:, 6:12].copy(), conditions=conditions)


def measured_of(doc: dict[str, Any], geometry: Geometry, parts: list[bytes | list]) -> Measured:
    """The campaign's samples from its stored batches in order: each a :meth:`Measured.to_bytes` string, or the
    samples as posted (a list, mm and deg: batches stored before they were parsed), parsed here.

    Raises:
        InputError: naming ``samples[k]`` when batches disagree on whether samples carry conditions.
    """
    return _joined(
        [Measured.from_bytes(p) if isinstance(p, bytes) else Measured.of(_session(doc, geometry, p)) for p in parts]
    )


def _joined(parts: list[Measured]) -> Measured:
    """The parts' samples in order, concatenated once (a post per few samples makes thousands of parts).

    Raises:
        InputError: naming the first sample without conditions, as one list of every sample would, when some parts
            carry conditions and others do not.
    """
    parts = [p for p in parts if p.n]
    offset = 0
    for part in parts:
        if (part.conditions is None) != (parts[0].conditions is None):
            k = 0 if parts[0].conditions is None else offset
            raise InputError(f"samples[{k}].conditions", MISSING_CONDITIONS)
        offset += part.n
    if not parts:
        return Measured(legs=np.empty((0, 6)), poses=np.empty((0, 6)), conditions=None)
    conditions = None if parts[0].conditions is None else np.vstack([p.conditions for p in parts])
    legs, poses = np.vstack([p.legs for p in parts]), np.vstack([p.poses for p in parts])
    return Measured(legs=legs, poses=poses, conditions=conditions)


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
    plan = CampaignPlan.from_dict({k: body[k] for k in PLAN_FIELDS if k in body and body[k] is not None})
    frame = body.get("frame", "base")
    if frame not in ("base", "tracker"):
        raise InputError("frame", f'expected "base" or "tracker", got {frame!r}')
    if "noise" not in body:
        raise InputError("noise", "required: the declared 1-sigma noise {position_mm, orientation_deg} (mm, deg)")
    noise = Noise.from_dict(body["noise"])
    chosen = _options(options if options is not None else body.get("options"))
    doc = {
        "plan": plan.to_dict(),
        "frame": frame,
        "noise": noise.to_dict(),
        "options": chosen.model_dump(mode="json"),
        "n_samples": 0,
        "state": None,
        "history": [],
    }
    if body.get("conditions") is not None:
        parse_conditions(body["conditions"], "conditions")  # checked now, stored as given
        doc["conditions"] = body["conditions"]
    step = first_poses(plan, geometry, noise, chosen, frame, campaign_candidates(geometry))
    doc["planned"] = step.summary()["next_poses"]
    return _answered(doc, step)


def add(doc: dict[str, Any], geometry: Geometry, measured: Measured, samples: Any) -> tuple[dict[str, Any], Measured]:
    """The document after ``samples`` (a list of ``{"leg_lengths", "pose"}``, mm and deg) with the new answer,
    and the posted samples parsed (what the caller stores beside the samples as posted).

    Args:
        doc: the campaign document.
        geometry: the actuator's nominal geometry.
        measured: the samples measured before (:func:`measured_of`).
        samples: the posted samples.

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
    n_before, limit = measured.n, doc["plan"]["max_poses"]
    if n_before + len(samples) > limit:
        raise InputError("samples", f"{n_before} measured and {len(samples)} posted exceed max_poses = {limit}")
    joined = _joined([measured, Measured.of(posted)])
    new = {**doc, "n_samples": joined.n, "history": list(doc["history"])}  # the lists that change are new
    session = _session_from(doc, geometry, joined)
    plan = CampaignPlan.from_dict(new["plan"], "plan")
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
    return _answered(new, step), Measured.of(posted)


def start_document(geometry: dict, body: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """:func:`start` on a stored actuator's geometry document (what the service's worker pool runs)."""
    return start(Geometry.from_dict(geometry, "actuator.geometry"), body, options)


def add_document(
    doc: dict[str, Any], geometry: dict, parts: list[bytes | list], samples: Any
) -> tuple[dict[str, Any], bytes]:
    """:func:`add` on a stored actuator's geometry document and the stored batches (:func:`measured_of`); the
    posted samples parsed as :meth:`Measured.to_bytes` (what the service's worker pool runs)."""
    geometry = Geometry.from_dict(geometry, "actuator.geometry")
    new, posted = add(doc, geometry, measured_of(doc, geometry, parts), samples)
    return new, posted.to_bytes()


def session_of(doc: dict[str, Any], geometry: Geometry, measured: Measured) -> Session:
    """The campaign's samples as a Session (what ``finish`` stores and calibrates).

    Raises:
        InputError: when nothing was measured.
    """
    if not measured.n:
        raise InputError("samples", "nothing measured yet: post measurements before finishing")
    return _session_from(doc, geometry, measured)


def finished_session(
    doc: dict[str, Any], geometry: dict, parts: list[bytes | list], options: dict[str, Any], campaign_id: int
) -> PreparedSession:
    """The finished campaign's Session (its samples, ``metadata.campaign``) made ready to store, from the stored
    batches (:func:`measured_of`) and the actuator's geometry document (a pool process runs it when it is big).

    Raises:
        InputError: nothing measured, or fewer samples than a calibration with ``options`` needs.
    """
    from app.services.stored_sessions import prepared

    nominal = Geometry.from_dict(geometry, "actuator.geometry")
    session = session_of(doc, nominal, measured_of(doc, nominal, parts))
    check_enough_samples(session, options)
    return prepared(replace(session, metadata={"campaign": campaign_id}))


def document_bytes(doc: dict[str, Any]) -> int:
    """About the size of the campaign's samples as a Session document's JSON text (bytes)."""
    return SAMPLE_JSON_BYTES * doc["n_samples"]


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


def _session_from(doc: dict[str, Any], geometry: Geometry, measured: Measured) -> Session:
    """The Session of parsed samples (what :func:`_session` of all samples as posted gives, without parsing)."""
    noise = Noise.from_dict(doc["noise"])
    return Session(geometry, noise, measured.legs, measured.poses, {}, doc["frame"], measured.conditions)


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
