"""The calibration Result document's schema (docs/formats.md): one pydantic model per block.

The one definition of the format: the OpenAPI description (``app/api/schemas/results.py`` re-exports these
models) and the readers of the blocks (``from_dict`` of :class:`factors.terms.fit.LegTermsFit`,
:class:`factors.terms.fit.ConditionsFit`, ... through :func:`read_block`) use them; :meth:`to_dict` of
each block writes this form (a round-trip test validates real results against it). Non-finite numbers are
stored as null, so numbers are nullable; extra fields are allowed, so that documents written by a newer
version still read back; fields later versions added have the defaults older documents imply.
"""

from __future__ import annotations

from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from kinematics.backlash import APPROACHES, DEFAULT_APPROACH
from kinematics.conditions import MODEL_TERMS
from kinematics.errors import validated

Number = float | None  # non-finite numbers are stored as null


class Open(BaseModel):
    """Base of response documents: extra fields are allowed (documents from newer versions)."""

    model_config = ConfigDict(extra="allow")


Block = TypeVar("Block", bound=Open)


def read_block(model: type[Block], doc: Any, where: str) -> Block:
    """``doc`` (a JSON value) validated as ``model``.

    Raises:
        InputError: naming the first invalid field's path under ``where`` (``leg_terms.tests[0].p_value``).
    """
    return validated(model, doc, where)


def number(value: float | None) -> float:
    """A stored number as a float: null (a non-finite number, stored as null) reads as NaN."""
    return float("nan") if value is None else float(value)


class GeometryPublic(Open):
    """A Geometry document (mm)."""

    platform_joints: list[list[float]]
    base_joints: list[list[float]]
    length_offsets: list[float]
    home_height: float
    length_scales: list[float] | None = None


class ParameterPublic(Open):
    """One estimated parameter (mm; ``ds{i}`` dimensionless)."""

    name: str
    value: Number
    std: Number


class CorrelationWarning(Open):
    """A strongly correlated parameter pair."""

    a: str
    b: str
    r: float


class SampleReport(Open):
    """Per-sample outcome of a calibration."""

    index: int
    weight: float
    outlier: bool
    residual_mm: list[Number]
    whitened_norm: Number = None
    whitened_residual: list[Number] | None = None
    component_weights: list[float]
    rejected_components: list[str]
    pose: list[float] | None = Field(None, description="the measured pose in the base frame (mm, deg)")


class Term(Open):
    """A parameter's coefficient in a combination."""

    name: str
    coefficient: float


class PriorShare(Open):
    """The prior group that sets a weak direction, and the prior's 1-sigma along it."""

    group: str
    sigma: float


class WeakDirection(Open):
    """A weakly identified parameter combination."""

    singular_value: Number
    combination: list[Term]
    prior: PriorShare | None = None


class IdentifiabilityPublic(Open):
    """SVD of the column-scaled measurement Jacobian."""

    rank: int
    condition_number: Number
    singular_values: list[Number]
    weak_directions: list[WeakDirection]


class MeanMax(Open):
    """Mean and max of an error."""

    mean: Number
    max: Number


class ErrorSummaryPublic(Open):
    """Pose errors over a set of poses (mm, deg)."""

    position_mm: MeanMax | None = None
    orientation_deg: MeanMax | None = None
    n_poses: int | None = None
    unreachable_samples: list[int] | None = None
    per_sample: dict[str, list[Number]] | None = Field(
        None, description="measured errors: each sample's position_mm and orientation_deg (null where unreachable)"
    )


class MeasuredPublic(Open):
    """FK of the measured legs against the measured poses, model and nominal."""

    model: ErrorSummaryPublic = Field(default_factory=ErrorSummaryPublic)
    nominal: ErrorSummaryPublic = Field(default_factory=ErrorSummaryPublic)


class HeldOutEvidencePublic(Open):
    """Whether the held-out samples support the predicted accuracy (factors.accuracy.held_out)."""

    observed_position_mm: Number = Field(description="mean held-out position error of the model, mm")
    expected_position_mm: Number = Field(description="its expectation if the prediction holds (with the noise), mm")
    expected_spread_mm: Number = Field(description="1-sigma sampling spread of that mean, mm")
    statistic: Number
    dof: int
    p_value: Number
    supported: bool | None = Field(description="False: the held-out data do not support the predicted accuracy")
    outlier_samples: list[int] = Field(description="held-out sample indices that are outliers of the held-out set")
    supported_without_outliers: bool | None
    level: Number
    statement: str


class ValidationPublic(ErrorSummaryPublic):
    """Accuracy on held-out samples: the model's figures, the nominal's beside them."""

    basis: Literal["truth", "measured"]
    in_sample: bool = Field(False, description="the samples include the calibration's own: no held-out accuracy")
    nominal: ErrorSummaryPublic = Field(default_factory=ErrorSummaryPublic)
    measured: MeasuredPublic = Field(default_factory=MeasuredPublic)
    evidence: HeldOutEvidencePublic | None = None


class ValidationRunPublic(ValidationPublic):
    """A validation run over HTTP: the validation block, the held-out session and whether it was re-registered."""

    session_id: int
    reregistered: bool


class RegistrationPublic(Open):
    """Where the tracker stood: poses [x, y, z, roll, pitch, yaw] (mm, deg), 6x6 covariances [rad, mm]."""

    frame: Literal["tracker"] = "tracker"
    gauge: str = ""
    base_T_tracker: list[float]
    platform_T_target: list[float]
    base_T_tracker_covariance: list[list[Number]]
    platform_T_target_covariance: list[list[Number]]
    initial_base_T_tracker: list[float] | None = None


class NoisePublic(Open):
    """Declared and estimated 1-sigma noise (mm, deg), estimated over declared per group."""

    learned: bool = False
    declared: dict[str, Any] = Field(description="the session's noise document (kinematics.session.Noise)")
    estimated: dict[str, float]
    ratio: dict[str, float] = {}
    redundancy: dict[str, float] = {}
    fixed: list[str] = []
    iterations: int = 0


class QualityPublic(Open):
    """The quality gate's verdict: usable or not, and why."""

    usable: bool = True
    reasons: list[str] = []
    rejected_share: float = 0.0
    gate: bool = True
    checks: dict[str, Any] = Field(default_factory=dict)


class Software(Open):
    """What computed the result."""

    name: str
    version: str


TermName = Literal[MODEL_TERMS]


class TermTestPublic(Open):
    """The likelihood-ratio test of one condition term."""

    term: TermName
    n_parameters: int
    lr_statistic: Number
    p_value: Number
    delta_aic: Number
    delta_bic: Number
    supported: bool


class ConditionRangePublic(Open):
    """[min, max] of the calibrated conditions."""

    elevation_deg: list[Number]
    temperature_c: list[Number]


class ConditionTermsPublic(Open):
    """The estimated condition terms (docs/conditions.md)."""

    reference: dict[str, Number] = Field(description="elevation_deg, temperature_c where the terms vanish")
    gravity_mm: dict[str, list[Number]] | None = Field(None, description="a and b per leg, mm")
    gravity_statics_mm: dict[str, list[Number]] | None = Field(
        None, description="w, x, y, z per leg (compliance times weight and its first moment per metre), mm"
    )
    thermal_per_k: list[Number] | None = Field(None, description="alpha per leg, 1/K")
    thermal_plates_per_k: dict[str, Number] | None = Field(
        None, description="base and platform ring expansion coefficients (shared by the legs), 1/K"
    )
    range: ConditionRangePublic | None = None


class ConditionsPublic(Open):
    """The ``conditions`` block of a Result with condition terms."""

    terms: list[TermName] = Field(description="terms in the model")
    requested: list[TermName] | None = Field(None, description="the terms the options asked for (null: the terms)")
    dropped: list[TermName] = Field([], description="requested, unsupported by the tests")
    reference: dict[str, Number]
    range: ConditionRangePublic
    tests: list[TermTestPublic] = []
    estimates: ConditionTermsPublic | None = Field(None, description="in a Result document: always present")


class StrokeSmoothnessPublic(Open):
    """The stroke spline's smoothness prior (:mod:`factors.terms.smoothness`)."""

    bend_mm: float = Field(ge=0, description="the S-curve's prior 1-sigma (sa), mm; 0: the stroke term is a quadratic")
    sigma_mm: float = Field(ge=0, description="the smoothness prior's 1-sigma (sb, sc), mm; 0 with the quadratic")
    declared: bool = Field(description="the options declared both (else the data chose them: the evidence)")
    log_evidence: Number = Field(None, description="the chosen priors' log evidence beyond the quadratic (nats)")


class LegTermsPublic(Open):
    """The ``leg_terms`` block of a Result with leg terms (docs/estimator.md, "Leg-space terms")."""

    terms: list[TermName] = Field(description="leg terms in the model")
    requested: list[TermName] | None = Field(None, description="the leg terms the options asked for (null: the terms)")
    dropped: list[TermName] = Field([], description="requested, unsupported by the tests")
    approach: Literal[APPROACHES] = Field(
        DEFAULT_APPROACH, description="how the calibration took the approach directions: sequence (sample order)"
    )
    tests: list[TermTestPublic] = []
    pitch_lead_mm: float | None = Field(None, gt=0, description="the pitch term's lead, mm")
    stroke_range_mm: list[tuple[float, float]] | None = Field(
        None, description="the stroke term's [min, max] per leg, mm"
    )
    stroke_smoothness: StrokeSmoothnessPublic | None = Field(None, description="with the stroke term")
    estimates: dict[str, list[Number] | list[list[Number]]] | None = Field(
        None,
        description="backlash_mm: k_i per leg; pitch_mm: [sine, cosine] per leg; stroke_mm: [u, u^2] per leg, "
        "then the spline part's three knots when it has one; mm (in a Result document: always present)",
    )


class SessionSummaryPublic(Open):
    """One of the sessions calibrated together."""

    index: int
    n_samples: int
    conditions: dict[str, Number] | None = None
    base_T_tracker: list[Number] | None = Field(None, description="x, y, z, roll, pitch, yaw (mm, deg)")
    session_id: int | None = Field(None, description="the stored session (REST)")


class AdequacyTestPublic(Open):
    """One adequacy test of the ``accuracy`` block (docs/estimator.md, "Accuracy and adequacy")."""

    name: str
    effect: str = Field(description="the unmodelled effect a significant test points at")
    statistic: Number
    dof: int
    p_value: Number
    significant: bool
    level: Number = Field(description="the Bonferroni level of the family")


class AccuracyPublic(Open):
    """What command accuracy to expect, and on what grounds (mm, deg; docs/formats.md). Every field has the
    default a document of an earlier version, which lacked it, implies."""

    covariance_position_mm: Number = Field(None, description="the covariance's mean command error over the workspace")
    covariance_orientation_deg: Number = None
    covariance_basis: str = ""
    cross_validated_position_mm: Number = Field(None, description="held-out prediction error, noise removed")
    cross_validated_orientation_deg: Number = None
    cross_validation: dict[str, Any] | None = None
    predicted_position_mm: Number = Field(None, description="what you will get: mean command position error")
    predicted_orientation_deg: Number = None
    predicted_basis: str = ""
    model_adequate: bool | None = None
    reasons: list[str] = []
    tests: list[AdequacyTestPublic] = []
    unseen: dict[str, float] = Field({}, description="declared sources the data cannot reveal, and their share (mm)")
    requirement: dict[str, Any] | None = Field(
        None,
        description="the required mean command position error (mm), whether the prediction meets it "
        "(meets: true, false, or null without a prediction) and the sentence saying so; null when none was declared",
    )
    repeatability_mm: Number = Field(
        None, description="what the machine adds to every command beyond a trusted instrument's noise, mm"
    )
    repeatability: dict[str, Any] | None = Field(None, description="how the repeatability was found")


class ResultPublic(Open):
    """The calibration Result document (docs/formats.md)."""

    model: GeometryPublic
    nominal: GeometryPublic
    parameters: list[ParameterPublic]
    covariance: list[list[Number]] = Field(description="mm^2, rows and columns in parameter order")
    covariance_method: str
    correlation_warnings: list[CorrelationWarning]
    calibrated_at: str | None = Field(None, description="when the calibration ran, ISO 8601 UTC")
    converged: bool
    iterations: int
    stage_iterations: dict[str, int]
    registration: RegistrationPublic | None = None
    final_error: Number
    variance_factor: Number
    noise: NoisePublic | None = None
    quality: QualityPublic | None = None
    accuracy: AccuracyPublic | None = None
    term_selection: dict[str, Any] | None = Field(
        None, description='with terms "auto": candidates (terms, held-out RMS, score, eligible), chosen, why'
    )
    samples: list[SampleReport]
    identifiability: IdentifiabilityPublic
    validation: ValidationPublic | None = None
    warnings: list[str]
    method: str
    options: dict[str, Any] = Field(description="the CalibrationOptions used (huber_k as applied)")
    timings_s: dict[str, float]
    software: Software
    conditions: ConditionsPublic | None = None
    leg_terms: LegTermsPublic | None = None
    sessions: list[SessionSummaryPublic] | None = None
