"""Calibration options: the one definition, shared by the library, the CLI and the REST API.

A pydantic model, so that the REST service uses it as its request schema
(OpenAPI included) and the library validates with the very same bounds.
Values are strict: ``true`` is not a number and ``"5"`` is not an integer.
Units: mm, and whitened (dimensionless) thresholds.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from factors.thresholds import HUBER_6D_K, HUBER_K, MAX_REJECTED_SHARE, TERM_TEST_LEVEL, TUKEY_C
from kinematics.conditions import MODEL_TERMS, STEEL_EXPANSION_PER_K, with_base_terms
from kinematics.errors import InputError, validated
from kinematics.materials import MATERIAL_NAMES, material_prior

METHODS = ("robust", "huber", "least-squares")


class StrictModel(BaseModel):
    """Base of the option models: unknown fields and coercions are refused.

    Construct from user input with :meth:`from_dict` (InputError naming the field); the
    constructor raises pydantic's ValidationError, which FastAPI turns into a 422.
    """

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)
    field_prefix: ClassVar[str] = "options"

    @classmethod
    def from_dict(cls, doc: Any, prefix: str | None = None):
        """Parse a JSON object; raises InputError naming the field (``options.method``)."""
        if doc is None:
            doc = {}
        if not isinstance(doc, dict):
            raise InputError(prefix or cls.field_prefix, "expected an object")
        return validated(cls, doc, prefix or cls.field_prefix, list(cls.model_fields))

    def to_dict(self) -> dict[str, Any]:
        """JSON form (every field, defaults included)."""
        return self.model_dump(mode="json")


class PriorSigmas(StrictModel):
    """1-sigma tolerance priors per parameter group, from the drawings (a +-t uniform tolerance is t / sqrt(3)).

    Unset groups fall back to ``prior_sigma_mm`` (``scale_prior_sigma`` for the scales).
    """

    field_prefix: ClassVar[str] = "options.priors"

    platform_joints_mm: float | None = Field(None, ge=1e-6, le=1e6, description="dp{i}: platform joints, mm")
    base_joints_mm: float | None = Field(None, ge=1e-6, le=1e6, description="db{i}: base joints, mm")
    length_offsets_mm: float | None = Field(None, ge=1e-6, le=1e6, description="dl{i}: leg-length offsets, mm")
    length_scales: float | None = Field(None, ge=1e-9, le=0.1, description="ds{i}: length scales (1)")
    gravity_mm: float | None = Field(None, ge=1e-6, le=1e6, description="ga{i}, gb{i}: gravity terms, mm")
    gravity_statics_mm: float | None = Field(
        None, ge=1e-6, le=1e6, description="sw{i} .. sz{i}: the gravity-statics term's coefficients, mm"
    )
    thermal_per_k: float | None = Field(
        None, ge=1e-9, le=1e-2, description="ta{i}: expansion coefficients about their prior mean, 1/K"
    )
    thermal_plates_per_k: float | None = Field(
        None, ge=1e-9, le=1e-2, description="tb, tp: the rings' expansion coefficients about their prior mean, 1/K"
    )
    backlash_mm: float | None = Field(
        None, ge=1e-6, le=1e6, description="bk{i}: the backlash term's length change per approach direction, mm"
    )
    pitch_mm: float | None = Field(None, ge=1e-6, le=1e6, description="pa{i}, pb{i}: the pitch term's amplitudes, mm")
    stroke_mm: float | None = Field(None, ge=1e-6, le=1e6, description="sq{i}: the stroke term's coefficients, mm")
    # the stroke spline's two priors: unset, chosen by the data (the evidence: factors.terms.smoothness)
    stroke_bend_mm: float | None = Field(
        None, ge=1e-6, le=1e3, description="sa{i}: the stroke spline's S-curve (the common change at its knots), mm"
    )
    stroke_smoothness_mm: float | None = Field(
        None, ge=1e-6, le=1e3, description="sb{i}, sc{i}: the stroke spline's smoothness prior (the bends), mm"
    )


class Materials(StrictModel):
    """What the legs and the plates are made of (:mod:`kinematics.materials`): sets the expansion coefficients'
    priors and the range the report checks them against."""

    field_prefix: ClassVar[str] = "options.materials"

    legs: Literal[MATERIAL_NAMES] | None = Field(None, description="the legs' material (the thermal term's alpha)")
    base: Literal[MATERIAL_NAMES] | None = Field(None, description="the base ring's (thermal-plates beta_base)")
    platform: Literal[MATERIAL_NAMES] | None = Field(None, description="the platform ring's (beta_platform)")


class ReferenceConditions(StrictModel):
    """Conditions at which the condition terms vanish (default: the mean of the data)."""

    field_prefix: ClassVar[str] = "options.reference_conditions"

    elevation_deg: float = Field(ge=-90, le=180, description="deg")
    temperature_c: float = Field(ge=-100, le=100, description="degrees Celsius")


class CalibrationOptions(StrictModel):
    """Options of :func:`factors.solve.pipeline.calibrate` (all optional).

    Attributes:
        method: ``"robust"`` (per-component Huber then Tukey, GTSAM LM on the kept
            components), ``"huber"`` (GTSAM's Huber on each 6-D factor) or ``"least-squares"``.
        prior_sigma_mm: 1-sigma of the zero-mean priors on all joint and offset
            parameters, mm; null switches the priors off (the pose set must then
            identify every parameter).
        huber_k: Huber threshold (whitened units); default 1.345 per component
            (robust) or 3.55 on the 6-D norm (huber).
        tukey_c: Tukey threshold (robust, whitened units); components beyond it are rejected.
        max_iterations: GTSAM LM iterations at most.
        relative_error_tol, absolute_error_tol: LM stopping tolerances.
        lambda_initial: LM initial damping.
        irls_max_iterations: IRLS iterations per linearisation (robust).
        scale_factors: also estimate a length-scale error ``ds{i}`` per leg (48-parameter model).
        scale_prior_sigma: 1-sigma of the zero-mean priors on ``ds{i}`` (dimensionless).
        estimate_noise: learn the noise scale per group (position, orientation, leg length) from the
            residuals (method robust); false keeps the declared noise for users who know it.
        priors: tolerance priors per parameter group (default: the actuator's, else ``prior_sigma_mm``).
        quality_gate: a calibration that fails the quality gate (:mod:`factors.solve.quality`) is not usable;
            false reports the reasons but keeps it usable.
        max_rejected_share: the gate's limit on the share of rejected pose components.
        terms: condition terms to estimate with the kinematic parameters, ``"gravity"`` (12 unknowns),
            ``"gravity-statics"`` (24 more; brings ``"gravity"``), ``"thermal"`` (6) and/or ``"thermal-plates"``
            (2 more; brings ``"thermal"``); the sessions must carry conditions (docs/conditions.md). The leg terms
            ``"backlash"`` (6 more), ``"pitch"`` (12, at ``pitch_lead_mm``) and ``"stroke"`` (12; 6 with the scale
            errors; :mod:`kinematics.leg_terms`) need no conditions. ``"auto"`` chooses the set by cross-validation
            (:mod:`factors.terms.selection`).
        pitch_lead_mm: the lead screws' lead (mm), which the ``pitch`` term needs.
        reference_conditions: where the terms vanish; default the mean of the data's conditions.
        thermal_expansion_per_k: prior mean of the legs' expansion coefficients (steel: 1.2e-5 /K).
        thermal_prior_sigma_per_k: prior 1-sigma of the expansion coefficients (1/K).
        materials: the legs', base's and platform's materials: their expansion priors (instead of the two
            above) and the plausible ranges the report checks (:mod:`kinematics.materials`).
        term_test_level: a term is reported supported when its likelihood-ratio test's p-value is below this.
        drop_unsupported_terms: refit without the unsupported terms (default); false keeps every requested term.
        required_accuracy_mm: mean command position error the use needs (mm; the service fills in the actuator's):
            a model the adequacy checks find inadequate fails the quality gate when its predicted accuracy
            exceeds it (a warning otherwise; docs/estimator.md, "Accuracy and adequacy").
        share_base_T_tracker: several tracker-frame sessions measured from one tracker position share one
            ``base_T_tracker`` (default: one per session). Per session, a per-leg length change is nearly a
            rigid motion of the tracker, so condition terms are far better determined with it shared.
    """

    method: Literal["robust", "huber", "least-squares"] = "robust"
    prior_sigma_mm: float | None = Field(10.0, ge=1e-6, le=1e6, description="null switches the priors off")
    huber_k: float | None = Field(None, gt=0, le=1e3, description="whitened units; default per method")
    tukey_c: float = Field(
        TUKEY_C, ge=1.0, le=1e3, description="whitened units; below 1 it would reject a third of clean data"
    )
    max_iterations: int = Field(100, ge=1, le=10_000)
    relative_error_tol: float = Field(1e-10, gt=0, le=1.0)
    absolute_error_tol: float = Field(1e-12, gt=0, le=1e6)
    lambda_initial: float = Field(1e-5, gt=0, le=1e10)
    irls_max_iterations: int = Field(100, ge=1, le=10_000)
    scale_factors: bool = Field(False, description="also estimate a length-scale error per leg (48 parameters)")
    scale_prior_sigma: float = Field(1e-3, ge=1e-9, le=0.1, description="prior 1-sigma of the scale errors")
    estimate_noise: bool = Field(True, description="learn the noise per group from the data (robust method)")
    priors: PriorSigmas | None = Field(None, description="tolerance priors per group (1 sigma)")
    quality_gate: bool = Field(True, description="fail calibrations the quality gate finds not usable")
    max_rejected_share: float = Field(
        MAX_REJECTED_SHARE, gt=0, le=1, description="quality gate: rejected components at most"
    )
    terms: list[Literal[MODEL_TERMS]] | Literal["auto"] = Field(
        default_factory=list,
        description="condition terms: gravity, gravity-statics (with gravity), thermal, thermal-plates (with "
        "thermal; docs/conditions.md); the leg terms backlash, pitch (with pitch_lead_mm), stroke "
        "(docs/estimator.md); "
        '"auto": the set that predicts '
        "held-out sessions best, the likelihood-ratio tests as a guard",
    )
    pitch_lead_mm: float | None = Field(
        None, gt=0, le=1000, description="the lead screws' lead, mm: the pitch term's period in leg length"
    )
    reference_conditions: ReferenceConditions | None = Field(
        None, description="where the condition terms vanish (default: the data's mean)"
    )
    thermal_expansion_per_k: float = Field(
        STEEL_EXPANSION_PER_K, ge=-1e-3, le=1e-3, description="prior mean of the expansion coefficients, 1/K"
    )
    thermal_prior_sigma_per_k: float = Field(
        1e-5, ge=1e-9, le=1e-2, description="prior 1-sigma of the expansion coefficients, 1/K"
    )
    term_test_level: float = Field(TERM_TEST_LEVEL, gt=0, lt=1, description="p-value below which a term is supported")
    drop_unsupported_terms: bool = Field(
        True, description="refit without the terms the data do not support (their tests stay in the result)"
    )
    required_accuracy_mm: float | None = Field(
        None,
        gt=0,
        le=1e3,
        description="mean command position error the use needs (mm; default the actuator's): a model the checks "
        "find inadequate is not usable when its widened predicted accuracy exceeds it",
    )
    share_base_T_tracker: bool = Field(
        False, description="tracker-frame sessions share one base_T_tracker (the tracker stayed in place)"
    )
    materials: Materials | None = Field(
        None, description="legs, base, platform materials: the expansion priors and their plausible ranges"
    )

    @field_validator("terms")
    @classmethod
    def _distinct_terms(cls, terms: list[str] | str) -> list[str] | str:
        if terms == "auto":
            return terms
        if len(set(terms)) != len(terms):
            raise ValueError("each term at most once")
        return with_base_terms(terms)

    def expansion_prior(self, part: str) -> tuple[float, float]:
        """(mean, 1-sigma) 1/K of the expansion prior of ``part`` (``legs``, ``base`` or ``platform``): the
        declared material's (:func:`kinematics.materials.material_prior`), else ``thermal_expansion_per_k`` and
        ``thermal_prior_sigma_per_k``."""
        material = getattr(self.materials, part) if self.materials is not None else None
        if material is not None:
            return material_prior(material)
        return self.thermal_expansion_per_k, self.thermal_prior_sigma_per_k

    @property
    def requested_terms(self) -> tuple[str, ...]:
        """The fixed terms asked for (none with ``"auto"``: the selection tries every identifiable set)."""
        return () if self.terms == "auto" else tuple(self.terms)

    @property
    def effective_huber_k(self) -> float:
        """The Huber threshold in use (whitened units)."""
        if self.huber_k is not None:
            return self.huber_k
        return HUBER_6D_K if self.method == "huber" else HUBER_K

    def to_dict(self) -> dict[str, Any]:
        """JSON form, with the Huber threshold actually used."""
        return {**super().to_dict(), "huber_k": self.effective_huber_k}
