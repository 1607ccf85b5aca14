"""Request and response schemas of the REST API (pydantic v2). Units: mm and deg.

Create and public schemas are separate; every request model forbids unknown
fields and refuses coercions (``true`` is not a number). Request bodies are
validated here for shape and type; :mod:`kinematics` then checks what needs the
model (finiteness after unit conversion, positive legs, unit quaternions), so
that library, CLI and HTTP give the same messages. Calibration options are
:class:`factors.options.CalibrationOptions` itself, the one definition.
"""

from __future__ import annotations

import json
import unicodedata
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import Path
from pydantic import AfterValidator, BaseModel, ConfigDict, Discriminator, Field, Tag, field_validator

from app.api.schemas.results import GeometryPublic, ResultPublic
from factors.options import CalibrationOptions, Materials, PriorSigmas
from kinematics.noise import NoiseDoc  # the noise block's one definition (re-exported: the REST schemas use it)
from kinematics.payload import PayloadDoc  # the payload block's one definition

POSE_EXAMPLE = [0.0, 0.0, 564.124, 0.0, 0.0, 0.0]
LEGS_EXAMPLE = [657.5005, 657.5005, 657.5613, 657.5004, 657.5004, 657.5613]
MAX_ID = 2**63 - 1
METADATA_MAX_DEPTH = 8
METADATA_MAX_BYTES = 65_536

# Identifiers in paths: positive 64-bit integers (larger ones are 422, never a database error).
Id = Annotated[int, Path(ge=1, le=MAX_ID)]


def _utc(value: datetime) -> datetime:
    # SQLite returns naive datetimes; everything is stored in UTC
    return value if value.tzinfo else value.replace(tzinfo=UTC)


UtcDatetime = Annotated[datetime, AfterValidator(_utc)]


class Strict(BaseModel):
    """Base of request bodies: unknown fields are rejected, values are not coerced."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vector6 = Annotated[list[float], Field(min_length=6, max_length=6)]


class WorkspaceDoc(Strict):
    """Half ranges of the poses about home the actuator may be commanded to."""

    position_mm: Vector3 = Field(description="x, y, z half ranges, mm")
    orientation_deg: Vector3 = Field(description="roll, pitch, yaw half ranges, deg")


class GeometryDoc(Strict):
    """A Geometry document (mm). ``{"preset": "paper"}`` or ``"paper"`` is accepted instead."""

    platform_joints: list[Vector3] = Field(min_length=6, max_length=6, description="6 x [x, y, z], platform frame, mm")
    base_joints: list[Vector3] = Field(min_length=6, max_length=6, description="6 x [x, y, z], base frame, mm")
    length_offsets: Vector6 | None = Field(None, description="6 values, mm; default zeros")
    home_height: float = Field(0.0, description="z of the platform origin at home, mm")
    length_scales: Vector6 | None = Field(None, description="6 values, mm of leg per mm commanded; default ones")
    stroke_mm: list[float] | list[list[float]] | None = Field(
        None, description="[min, max] commanded leg length for all legs, or one pair per leg, mm"
    )
    workspace: WorkspaceDoc | None = Field(None, description="declared workspace about home")
    payload: PayloadDoc | None = Field(None, description="the payload: with gravity-statics, one compliance per leg")


class PresetRef(Strict):
    """A reference to a geometry preset."""

    preset: str = Field(examples=["paper"])


GeometryIn = GeometryDoc | PresetRef | str


def geometry_document(value: GeometryIn) -> Any:
    """The plain JSON form of a geometry field (for :meth:`kinematics.geometry.Geometry.from_dict`)."""
    return value if isinstance(value, str) else value.model_dump(exclude_none=True)


class ConditionDefaults(Strict):
    """What the actuator says about condition terms: the default of its calibrations (docs/conditions.md)."""

    thermal_expansion_per_k: float | None = Field(
        None, ge=-1e-3, le=1e-3, description="legs' expansion coefficient, 1/K (steel 1.2e-5, aluminium 2.3e-5)"
    )
    thermal_prior_sigma_per_k: float | None = Field(None, ge=1e-9, le=1e-2, description="its prior 1-sigma, 1/K")
    reference_conditions: ConditionsDoc | None = Field(
        None, description="fixed reference conditions, so that campaigns' length offsets compare (drift)"
    )
    materials: Materials | None = Field(
        None, description="legs, base, platform materials: the expansion priors and plausible ranges"
    )


def readable_name(name: str) -> str:
    """An actuator's name, stripped; blank names and control or direction-override characters (which make text read
    other than it is stored on pages and reports) are refused (ValueError)."""
    if not name.strip():
        raise ValueError("must not be blank")
    bad = [c for c in name if unicodedata.category(c) in ("Cc", "Cf")]
    if bad:
        raise ValueError(f"must not hold control or formatting characters (found {', '.join(map(ascii, bad))})")
    return name.strip()


class ActuatorFields(Strict):
    """What an operator may set on an actuator (and correct later with ``PATCH``): all but the geometry."""

    name: str = Field(min_length=1, max_length=200, examples=["QTT subreflector"])
    priors: PriorSigmas | None = Field(
        None, description="tolerance priors (1 sigma) from the drawings: the default of its calibrations"
    )
    condition_defaults: ConditionDefaults | None = Field(
        None, description="expansion coefficient and reference conditions: the default of its calibrations"
    )
    required_accuracy_mm: float | None = Field(
        None, gt=0, le=100, description="the command accuracy the telescope needs (mm): drawn on the actuator page"
    )

    @field_validator("name")
    @classmethod
    def _readable_name(cls, name: str) -> str:
        return readable_name(name)

    def stored_fields(self, given: set[str]) -> dict[str, Any]:
        """The ``given`` fields as stored (priors and defaults without their unset members; empty ones as null)."""
        out: dict[str, Any] = {}
        for key in given & {"name", "priors", "condition_defaults", "required_accuracy_mm"}:
            value = getattr(self, key)
            out[key] = value.model_dump(exclude_none=True) or None if isinstance(value, BaseModel) else value
        return out


class ActuatorCreate(ActuatorFields):
    """Body of ``POST /v1/actuators``."""

    geometry: GeometryIn = Field(examples=["paper"])


class ActuatorPublic(BaseModel):
    """An actuator as returned by the API."""

    id: int
    name: str
    geometry: dict[str, Any]
    priors: dict[str, float | None] | None = None
    condition_defaults: dict[str, Any] | None = None
    required_accuracy_mm: float | None = None
    created_at: UtcDatetime


class Quaternion(Strict):
    """A unit quaternion."""

    x: float
    y: float
    z: float
    w: float


class PoseQuaternion(Strict):
    """A pose as position (mm) and unit quaternion."""

    position: Vector3
    quaternion: Quaternion


class PoseRotation(Strict):
    """A pose as position (mm) and 3x3 rotation matrix."""

    position: Vector3
    rotation: list[Vector3] = Field(min_length=3, max_length=3)


def _pose_form(value: Any) -> str:
    if isinstance(value, dict):
        return "rotation" if "rotation" in value else "quaternion"
    return "euler"


Pose = Annotated[
    Annotated[Vector6, Tag("euler")]
    | Annotated[PoseQuaternion, Tag("quaternion")]
    | Annotated[PoseRotation, Tag("rotation")],
    Discriminator(_pose_form),
]


class ConditionsDoc(Strict):
    """Operating conditions (docs/conditions.md)."""

    elevation_deg: float = Field(ge=-90, le=180, description="telescope elevation, deg")
    temperature_c: float = Field(ge=-100, le=100, description="leg temperature, degrees Celsius")


class SampleDoc(Strict):
    """One sample: commanded leg lengths (mm, or encoder units with a ``legs`` block) and the measured pose."""

    leg_lengths: Vector6 = Field(examples=[LEGS_EXAMPLE])
    pose: Pose = Field(
        examples=[POSE_EXAMPLE],
        description="[x, y, z, roll, pitch, yaw] (mm, deg), or {position, quaternion{x,y,z,w}} or {position, rotation}",
    )
    conditions: ConditionsDoc | None = Field(None, description="this sample's conditions (overrides the session's)")


class LegUnits(Strict):
    """Leg readings in encoder units: ``length_mm = zero_mm + scale_mm_per_unit * reading``."""

    unit: Literal["mm", "rev", "count"] = "mm"
    scale_mm_per_unit: Vector6 | None = None
    zero_mm: Vector6 | None = None


def _bounded_metadata(value: dict[str, Any]) -> dict[str, Any]:
    def depth(v: Any) -> int:
        if isinstance(v, dict):
            return 1 + max((depth(x) for x in v.values()), default=0)
        if isinstance(v, list):
            return 1 + max((depth(x) for x in v), default=0)
        return 0

    if depth(value) > METADATA_MAX_DEPTH:
        raise ValueError(f"nested deeper than {METADATA_MAX_DEPTH} levels")
    if len(json.dumps(value)) > METADATA_MAX_BYTES:
        raise ValueError(f"larger than {METADATA_MAX_BYTES} bytes as JSON")
    return value


Metadata = Annotated[dict[str, Any], AfterValidator(_bounded_metadata)]


class SessionCreate(Strict):
    """Body of ``POST /v1/actuators/{id}/sessions`` as JSON (CSV is accepted too)."""

    geometry: GeometryIn | None = Field(None, description="default: the actuator's")
    frame: Literal["base", "tracker"] = Field(
        "base", description="'base': platform poses in the base frame; 'tracker': target poses in the tracker frame"
    )
    legs: LegUnits | None = None
    noise: NoiseDoc
    conditions: ConditionsDoc | None = Field(None, description="the session's elevation and temperature")
    tracker_scale_ppm: float | None = Field(
        None,
        ge=0,
        le=1e4,
        description="the instrument's scale uncertainty, 1 sigma, ppm (self-calibration cannot see it)",
    )
    tracker_drift_mm: float | None = Field(
        None, ge=0, le=1e3, description="a constant drift of the instrument, 1 sigma, mm (likewise)"
    )
    samples: list[SampleDoc] = Field(min_length=1)
    metadata: Metadata = Field(default_factory=dict, description=f"free-form, at most {METADATA_MAX_DEPTH} levels")


class SessionPublic(BaseModel):
    """A stored session: its parsed, validated document (mm, deg; encoder readings converted, poses as
    Euler angles). The body as uploaded is kept on the server beside it."""

    id: int
    actuator_id: int
    n_samples: int
    content_type: str
    created_at: UtcDatetime
    removed_at: UtcDatetime | None = Field(None, description="removed by an operator (kept: a calibration used it)")
    removed_reason: str | None = None
    document: dict[str, Any] | None = Field(None, description="the parsed Session document (GET of one session)")
    warnings: list[str] = Field(default_factory=list, description="the input checks' warnings (upload answer)")

    @classmethod
    def of(cls, stored: Any, with_document: bool, warnings: list[str] | None = None) -> SessionPublic:
        """The client view of a stored session (its parsed document only when asked)."""
        return cls(
            id=stored.id,
            actuator_id=stored.actuator_id,
            n_samples=stored.n_samples,
            content_type=stored.content_type,
            created_at=stored.created_at,
            removed_at=stored.removed_at,
            removed_reason=stored.removed_reason,
            document=stored.document if with_document else None,
            warnings=warnings or [],
        )


class Problem(BaseModel):
    """An RFC 9457 problem document."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    field: str | None = None


class MultiCalibrationCreate(Strict):
    """Body of ``POST /v1/actuators/{id}/calibrations``: several sessions calibrated together."""

    sessions: list[Annotated[int, Field(ge=1, le=MAX_ID)]] = Field(
        min_length=1, max_length=50, description="ids of the actuator's sessions; they share the parameters"
    )
    options: CalibrationOptions | None = Field(None, description='e.g. {"terms": ["gravity", "thermal"]}')


JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class CalibrationAccepted(BaseModel):
    """Answer of a calibration request (202)."""

    id: int
    status: JobStatus
    url: str


class JobError(BaseModel):
    """Why a calibration job failed."""

    model_config = ConfigDict(extra="allow")

    title: str
    detail: str
    field: str | None = None


class CalibrationPublic(BaseModel):
    """A calibration job: status, and the Result document once succeeded."""

    id: int
    session_id: int
    session_ids: list[int] | None = Field(None, description="sessions calibrated together (first: session_id)")
    actuator_id: int
    status: JobStatus
    result: ResultPublic | None = None
    error: JobError | None = None
    created_at: UtcDatetime
    started_at: UtcDatetime | None = None
    finished_at: UtcDatetime | None = None
    solve_seconds: float | None = Field(None, description="time in the solver process, s")


class CalibrationSummary(BaseModel):
    """A calibration in an actuator's history (no result body)."""

    id: int
    session_id: int
    session_ids: list[int] | None = Field(None, description="sessions calibrated together (first: session_id)")
    status: JobStatus
    created_at: UtcDatetime
    finished_at: UtcDatetime | None = None
    converged: bool | None = None
    validation_position_mm: float | None = None
    predicted_position_mm: float | None = Field(None, description="what the calibration will give, mm (accuracy)")
    model_adequate: bool | None = None
    required_position_mm: float | None = Field(None, description="the requirement it was held to, mm (or null)")
    meets_requirement: bool | None = Field(
        None, description="whether the predicted accuracy meets it (null: no requirement, or no prediction)"
    )


class PresetPublic(BaseModel):
    """A geometry preset and its workspace (mm, deg)."""

    name: str
    description: str
    geometry: GeometryPublic
    workspace: dict[str, list[float]]
