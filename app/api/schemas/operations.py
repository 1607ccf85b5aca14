"""Schemas of the operations on a calibration or actuator: kinematics, design, drift, registration, validation."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field, model_validator

from app.api.schemas.documents import LEGS_EXAMPLE, MAX_ID, POSE_EXAMPLE, ConditionsDoc, NoiseDoc, Strict, Vector6
from app.api.schemas.results import RegistrationPublic, ValidationPublic
from factors.drift.schema import DriftDocument
from kinematics.backlash import APPROACHES, DEFAULT_APPROACH
from kinematics.conditions import TERMS


class ConditionsUsed(BaseModel):
    """The conditions the answer is for, and how they were chosen."""

    elevation_deg: float
    temperature_c: float
    terms: list[str] = Field(default_factory=list, description="the model's condition terms")
    note: str


class LegTermsUsed(BaseModel):
    """The leg terms the commands include, and the approach they assume (docs/estimator.md)."""

    terms: list[str] = Field(description="backlash, pitch, stroke: those of the model")
    approach: Literal[APPROACHES]
    backlash_mm: list[float] | None = Field(None, description="k_i per leg, mm")
    pitch_mm: list[list[float]] | None = Field(None, description="[sine, cosine] amplitude per leg, mm")
    stroke_mm: list[list[float]] | None = Field(None, description="the stroke term's [u, u^2] coefficients per leg, mm")
    note: str


class KinematicsIn(Strict):
    """What inverse and forward kinematics share: limits, conditions, the leg terms' approach."""

    allow_outside_limits: bool = Field(False, description="experts only: skip the declared stroke and workspace")
    conditions: ConditionsDoc | None = Field(None, description="default: the model's reference conditions")
    approach: Literal[APPROACHES] = Field(
        DEFAULT_APPROACH,
        description="a model with the backlash term: sequence (rows in order, each leg from its previous "
        "command), below, above, or none (the play's middle)",
    )
    previous_leg_lengths: Vector6 | None = Field(
        None, description="approach sequence: the legs' commands before the first row (mm)"
    )


class PosesIn(KinematicsIn):
    """Poses for inverse kinematics (mm, deg)."""

    poses: list[Vector6] = Field(min_length=1, examples=[[POSE_EXAMPLE]])


class LegLengthsOut(BaseModel):
    """Commanded leg lengths (mm)."""

    leg_lengths: list[list[float]]
    limits: str = Field(description="which limits were checked")
    conditions: ConditionsUsed | None = None
    leg_terms: LegTermsUsed | None = None


class LegLengthsIn(KinematicsIn):
    """Leg lengths for forward kinematics (mm)."""

    leg_lengths: list[Vector6] = Field(min_length=1, examples=[[LEGS_EXAMPLE]])


class PosesOut(BaseModel):
    """Poses (mm, deg); null where no pose reaches the leg lengths."""

    poses: list[list[float] | None]
    converged: list[bool]
    limits: str = Field(description="which limits were checked")
    conditions: ConditionsUsed | None = None
    leg_terms: LegTermsUsed | None = None


class ConditionPlanCreate(Strict):
    """The conditions a design should recommend (docs/conditions.md, "Designing")."""

    terms: list[Literal[TERMS]] = Field(default_factory=lambda: ["gravity", "thermal"], min_length=1, max_length=4)
    elevation_range_deg: list[float] = Field([20.0, 88.0], min_length=2, max_length=2, description="[min, max], deg")
    temperature_range_c: list[float] = Field([5.0, 20.0], min_length=2, max_length=2, description="[min, max], C")


MAX_DESIGN_WORK = 200_000  # samples x candidates of one design request (~9 s here; 200 x 3,000 took ~26 s)


class DesignCreate(Strict):
    """Body of ``POST /v1/actuators/{id}/designs``: how many poses, where, by which criterion.

    ``samples x candidates`` is bounded by ``MAX_DESIGN_WORK`` (its cost grows with both), so one request
    cannot occupy a worker process for half a minute; larger designs run with ``subcal design``."""

    samples: int = Field(50, ge=7, le=200)
    scale: float = Field(1.0, ge=1e-3, le=2, description="workspace scale of the measurable region")
    criterion: Literal["d-optimal", "validation"] = "d-optimal"
    noise: NoiseDoc | None = Field(None, description="default: the paper's mid level, +- read as 3 sigma")
    stroke_mm: list[float] | None = Field(None, min_length=2, max_length=2, description="[min, max] leg length, mm")
    candidates: int = Field(2000, ge=50, le=3000)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    conditions: ConditionPlanCreate | None = Field(
        None, description="also recommend the (elevation, temperature) conditions to measure at"
    )
    leg_terms: list[Literal["pitch", "stroke", "scale"]] = Field(
        default_factory=list,
        description="leg-space terms to design for with the parameters (stroke: spread each leg over its stroke)",
    )
    approach: Literal["as-designed", "both-sides"] = Field(
        "as-designed",
        description="both-sides: measure each designed pose from below and from above (1 mm moves in z about it), "
        "so that a play in the legs' nuts (backlash) is seen",
    )

    @model_validator(mode="after")
    def _bounded_work(self) -> DesignCreate:
        work = self.samples * self.candidates
        if work > MAX_DESIGN_WORK:
            raise ValueError(
                f"samples x candidates = {self.samples} x {self.candidates} = {work:,} exceeds {MAX_DESIGN_WORK:,}: "
                f"use at most {MAX_DESIGN_WORK // self.samples} candidates for {self.samples} samples, or run "
                "`subcal design` locally"
            )
        return self


class DesignPublic(BaseModel):
    """A designed pose set (mm, deg), the document ``subcal ik --poses`` reads."""

    poses: list[list[float]]
    criterion: str
    log_det_information: float
    predicted_rms_position_error_mm: float
    candidates: int
    exchanges: int
    term_sigmas: dict[str, Any] | None = Field(
        None,
        description="with pose-dependent terms (gravity-statics, thermal-plates): each term's RMS predicted 1-sigma "
        "with this design and (latin_hypercube) with a Latin hypercube of the same size",
    )
    conditions: dict[str, Any] | None = Field(
        None, description="the recommended conditions: calibration, held_out, per_leg_functions, why"
    )
    approach: str = Field("as-designed", description="the order the poses are listed in: as-designed or both-sides")
    leg_term_sigmas: dict[str, Any] = Field(
        description="each leg-space term's (backlash, pitch, stroke, scale) RMS predicted 1-sigma were it estimated "
        "with the parameters from these poses in this order, and (latin_hypercube) from a Latin hypercube of as many"
    )
    leg_term_units: dict[str, str] = Field(description="the unit of each leg-space term's coefficients")


class DriftPublic(DriftDocument):
    """Drift between two calibrations of one actuator: the drift document (factors/drift/schema.py) and the two
    calibrations compared."""

    from_calibration: int
    to_calibration: int


class RegistrationCreate(Strict):
    """Body of ``POST /v1/calibrations/{id}/registrations``: a tracker-frame session of the moved tracker."""

    session_id: int = Field(ge=1, le=MAX_ID, description="a stored tracker-frame session (6 poses or more)")
    estimate_target: bool = Field(False, description="also re-estimate platform_T_target")


class ReregistrationPublic(BaseModel):
    """The tracker's new registration, the model fixed, and the held-out accuracy through it."""

    registration: RegistrationPublic
    leg_rms_before_mm: float | None
    leg_rms_after_mm: float
    rejected_components: int
    estimated_target: bool
    converged: bool = Field(description="the re-registration's final solve stopped by its tolerance")
    warnings: list[str] = Field(default_factory=list, description="non-convergence, an unavailable covariance")
    validation: ValidationPublic = Field(description="measured-basis validation of the session through it")


class ValidationCreate(Strict):
    """Body of ``POST /v1/calibrations/{id}/validations``: a held-out session of the same actuator."""

    session_id: int = Field(ge=1, le=MAX_ID, description="a stored session with held-out poses")
    reregister: bool = Field(False, description="tracker frame: re-fit the tracker's pose first (a new campaign)")
    in_sample: bool = Field(
        False, description="accept a session the calibration used: stored as in_sample, never as held-out accuracy"
    )
