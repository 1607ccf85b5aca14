"""Request and response schemas of the REST API (pydantic v2). Units: mm and deg.

Create and public schemas are separate; every request model forbids unknown
fields. The heavy validation (shapes, finiteness, sample indices) is done by
:mod:`kinematics` so that library, CLI and HTTP give the same messages.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import Path
from pydantic import AfterValidator, BaseModel, ConfigDict, Field

PAPER_GEOMETRY_EXAMPLE = "paper"
POSE_EXAMPLE = [0.0, 0.0, 564.124, 0.0, 0.0, 0.0]
LEGS_EXAMPLE = [657.5005, 657.5005, 657.5613, 657.5004, 657.5004, 657.5613]
MAX_ID = 2**63 - 1

# Identifiers in paths: positive 64-bit integers (larger ones are 422, never a database error).
Id = Annotated[int, Path(ge=1, le=MAX_ID)]


def _utc(value: datetime) -> datetime:
    # SQLite returns naive datetimes; everything is stored in UTC
    return value if value.tzinfo else value.replace(tzinfo=UTC)


UtcDatetime = Annotated[datetime, AfterValidator(_utc)]


class Strict(BaseModel):
    """Base of request bodies: unknown fields are rejected, not ignored."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class GeometryDoc(Strict):
    """A Geometry document (mm). ``{"preset": "paper"}`` or ``"paper"`` is accepted instead."""

    platform_joints: list[list[float]] = Field(description="6 x [x, y, z] in the platform frame, mm")
    base_joints: list[list[float]] = Field(description="6 x [x, y, z] in the base frame, mm")
    length_offsets: list[float] | None = Field(None, description="6 values, mm; default zeros")
    home_height: float = Field(0.0, description="z of the platform origin at home, mm")


class PresetRef(Strict):
    """A reference to a geometry preset."""

    preset: str = Field(examples=["paper"])


class ActuatorCreate(Strict):
    """Body of ``POST /v1/actuators``."""

    name: str = Field(min_length=1, max_length=200, examples=["QTT subreflector"])
    geometry: GeometryDoc | PresetRef | str = Field(examples=["paper"])


class ActuatorPublic(BaseModel):
    """An actuator as returned by the API."""

    id: int
    name: str
    geometry: dict[str, Any]
    created_at: UtcDatetime


class NoiseDoc(Strict):
    """1-sigma measurement noise."""

    position_mm: float = Field(examples=[0.0167], description="per position component, mm")
    orientation_deg: float = Field(examples=[0.00167], description="per Euler angle, deg")
    leg_length_mm: float = Field(0.0, description="per leg reading, mm")


class SampleDoc(Strict):
    """One sample: commanded leg lengths (mm) and the measured pose (mm, deg)."""

    leg_lengths: list[float] = Field(examples=[LEGS_EXAMPLE])
    pose: list[float] | dict[str, Any] = Field(
        examples=[POSE_EXAMPLE],
        description="[x, y, z, roll, pitch, yaw] (mm, deg), or {position, quaternion{x,y,z,w}} or {position, rotation}",
    )


class LegUnits(Strict):
    """Leg readings in encoder units: ``length_mm = zero_mm + scale_mm_per_unit * reading``."""

    unit: Literal["mm", "rev", "count"] = "mm"
    scale_mm_per_unit: list[float] | None = Field(None, min_length=6, max_length=6)
    zero_mm: list[float] | None = Field(None, min_length=6, max_length=6)


class SessionCreate(Strict):
    """Body of ``POST /v1/actuators/{id}/sessions`` as JSON (CSV is accepted too)."""

    geometry: GeometryDoc | PresetRef | str | None = Field(None, description="default: the actuator's")
    frame: Literal["base", "tracker"] = Field(
        "base", description="'base': platform poses in the base frame; 'tracker': target poses in the tracker frame"
    )
    legs: LegUnits | None = None
    noise: NoiseDoc
    samples: list[SampleDoc] = Field(min_length=1)
    metadata: dict[str, Any] = Field(default_factory=dict)


class SessionPublic(BaseModel):
    """A stored session (its document is the parsed form; ``raw`` is kept as uploaded)."""

    id: int
    actuator_id: int
    n_samples: int
    content_type: str
    created_at: UtcDatetime
    document: dict[str, Any] | None = None

    @classmethod
    def of(cls, stored: Any, with_document: bool) -> SessionPublic:
        """The client view of a stored session (its parsed document only when asked)."""
        return cls(
            id=stored.id,
            actuator_id=stored.actuator_id,
            n_samples=stored.n_samples,
            content_type=stored.content_type,
            created_at=stored.created_at,
            document=stored.document if with_document else None,
        )


class CalibrationCreate(Strict):
    """Body of ``POST /v1/sessions/{id}/calibrations``: calibration options (all optional)."""

    method: Literal["robust", "huber", "least-squares"] = "robust"
    prior_sigma_mm: float | None = Field(10.0, gt=0, le=1e6, description="null switches the priors off")
    huber_k: float | None = Field(None, gt=0, le=1e3)
    tukey_c: float = Field(3.5, gt=0, le=1e3)
    max_iterations: int = Field(100, ge=1, le=10_000)
    scale_factors: bool = Field(False, description="also estimate a length-scale error per leg (48 parameters)")
    scale_prior_sigma: float = Field(1e-3, ge=1e-9, le=0.1, description="prior 1-sigma of the scale errors")


class Problem(BaseModel):
    """An RFC 9457 problem document."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    field: str | None = None


class CalibrationAccepted(BaseModel):
    """Answer of a calibration request (202)."""

    id: int
    status: Literal["queued", "running", "succeeded", "failed"]
    url: str


class CalibrationPublic(BaseModel):
    """A calibration job: status, and the Result document once succeeded."""

    id: int
    session_id: int
    actuator_id: int
    status: Literal["queued", "running", "succeeded", "failed"]
    result: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    created_at: UtcDatetime
    started_at: UtcDatetime | None = None
    finished_at: UtcDatetime | None = None
    solve_seconds: float | None = Field(None, description="time in the solver process, s")


class CalibrationSummary(BaseModel):
    """A calibration in an actuator's history (no result body)."""

    id: int
    session_id: int
    status: Literal["queued", "running", "succeeded", "failed"]
    created_at: UtcDatetime
    finished_at: UtcDatetime | None = None
    converged: bool | None = None
    validation_position_mm: float | None = None


class PosesIn(Strict):
    """Poses for inverse kinematics (mm, deg)."""

    poses: list[list[float]] = Field(min_length=1, examples=[[POSE_EXAMPLE]])


class LegLengthsOut(BaseModel):
    """Commanded leg lengths (mm)."""

    leg_lengths: list[list[float]]


class LegLengthsIn(Strict):
    """Leg lengths for forward kinematics (mm)."""

    leg_lengths: list[list[float]] = Field(min_length=1, examples=[[LEGS_EXAMPLE]])


class PosesOut(BaseModel):
    """Poses (mm, deg); null where no pose reaches the leg lengths."""

    poses: list[list[float] | None]
    converged: list[bool]


class Health(BaseModel):
    """Liveness and database status."""

    status: Literal["ok", "degraded"]
    version: str
    database: str


class DesignCreate(Strict):
    """Body of ``POST /v1/actuators/{id}/designs``: how many poses, where, by which criterion."""

    samples: int = Field(50, ge=7, le=200)
    scale: float = Field(1.0, gt=0, le=2, description="workspace scale of the measurable region")
    criterion: Literal["d-optimal", "validation"] = "d-optimal"
    noise: NoiseDoc | None = Field(None, description="default: the paper's mid level, +- read as 3 sigma")
    stroke_mm: list[float] | None = Field(None, min_length=2, max_length=2, description="[min, max] leg length, mm")
    candidates: int = Field(2000, ge=50, le=3000)
    seed: int = Field(0, ge=0, le=2**32 - 1)


class DesignPublic(BaseModel):
    """A designed pose set (mm, deg), the document ``subcal ik --poses`` reads."""

    poses: list[list[float]]
    criterion: str
    log_det_information: float
    predicted_rms_position_error_mm: float
    candidates: int
    exchanges: int


class DriftParameter(BaseModel):
    """One parameter's change between two calibrations (mm)."""

    name: str
    a: float
    b: float
    difference: float
    std: float
    z: float
    significant: bool


class DriftPublic(BaseModel):
    """Drift between two calibrations of one actuator."""

    from_calibration: int
    to_calibration: int
    mahalanobis: float
    mahalanobis_squared: float
    dof: int
    p_value: float
    changed: bool
    z_threshold: float
    significant: list[str]
    parameters: list[DriftParameter]
