"""Accuracy of a calibrated model on held-out samples.

Two figures: (1) ``measured``: FK of the measured legs with the model against
the measured pose (includes the measurement noise; needs no truth); (2) with a
truth, the paper's metric (docs/formats.md, accuracy protocol): the model
commands the legs for the target poses, the true machine's FK gives the
reached pose. Tracker-frame held-out sessions are mapped into the base frame
with a registration first.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from factors.accuracy.held_out import HeldOutEvidence, held_out_evidence
from factors.result.reader import ReadsBlock
from factors.result.registration import Registration
from factors.result.schema import ErrorSummaryPublic, ValidationPublic, number
from factors.thresholds import SAME_POSE_SCALE
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.metrics import commanded_pose_errors, commanded_pose_errors_at, pose_errors
from kinematics.session import Session
from kinematics.transforms import matrix_pose, pose_matrix


@dataclass(frozen=True, kw_only=True)
class ErrorSummary:
    """Mean and max of pose errors over a set of poses (mm, deg)."""

    position_mean_mm: float
    position_max_mm: float
    orientation_mean_deg: float
    orientation_max_deg: float
    n_poses: int

    @classmethod
    def of(cls, position_mm: np.ndarray, angle_rad: np.ndarray) -> ErrorSummary:
        """From per-pose position errors (mm) and rotation angles (rad)."""
        deg = np.rad2deg(angle_rad)
        return cls(
            position_mean_mm=float(np.mean(position_mm)),
            position_max_mm=float(np.max(position_mm)),
            orientation_mean_deg=float(np.mean(deg)),
            orientation_max_deg=float(np.max(deg)),
            n_poses=int(np.size(position_mm)),
        )

    def to_dict(self) -> dict[str, Any]:
        """``{"position_mm": {mean, max}, "orientation_deg": {mean, max}, "n_poses"}``."""
        return {
            "position_mm": {"mean": self.position_mean_mm, "max": self.position_max_mm},
            "orientation_deg": {"mean": self.orientation_mean_deg, "max": self.orientation_max_deg},
            "n_poses": self.n_poses,
        }

    @classmethod
    def from_block(cls, block: ErrorSummaryPublic, where: str) -> ErrorSummary | None:
        """The summary of a validated block (null numbers read as NaN), or None when it has no position figures.

        Raises:
            InputError: naming ``where.orientation_deg`` when the position figures come without orientation ones.
        """
        if block.position_mm is None:
            return None
        if block.orientation_deg is None:
            raise InputError(f"{where}.orientation_deg", "expected {mean, max} (deg) beside position_mm")
        return cls(
            position_mean_mm=number(block.position_mm.mean),
            position_max_mm=number(block.position_mm.max),
            orientation_mean_deg=number(block.orientation_deg.mean),
            orientation_max_deg=number(block.orientation_deg.max),
            n_poses=block.n_poses or 0,
        )


@dataclass(frozen=True, kw_only=True)
class MeasuredErrors:
    """FK of the measured legs against the measured poses: a summary (None if nothing converged).

    Attributes:
        per_sample_position_mm, per_sample_orientation_deg: each sample's errors (NaN where unreachable).
    """

    summary: ErrorSummary | None
    unreachable_samples: tuple[int, ...] = ()
    per_sample_position_mm: tuple[float, ...] = ()
    per_sample_orientation_deg: tuple[float, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The summary's fields, ``unreachable_samples`` and ``per_sample`` errors."""
        out = self.summary.to_dict() if self.summary else {}
        per_sample = {
            "position_mm": list(self.per_sample_position_mm),
            "orientation_deg": list(self.per_sample_orientation_deg),
        }
        return {**out, "unreachable_samples": list(self.unreachable_samples), "per_sample": per_sample}

    @classmethod
    def from_block(cls, block: ErrorSummaryPublic, where: str) -> MeasuredErrors:
        """The errors of a validated block (null per-sample errors read as NaN)."""
        per = block.per_sample or {}
        return cls(
            summary=ErrorSummary.from_block(block, where),
            unreachable_samples=tuple(block.unreachable_samples or ()),
            per_sample_position_mm=tuple(number(v) for v in per.get("position_mm", [])),
            per_sample_orientation_deg=tuple(number(v) for v in per.get("orientation_deg", [])),
        )


@dataclass(frozen=True, kw_only=True)
class Validation(ReadsBlock):
    """Accuracy of a model on held-out samples, the nominal's beside it.

    Attributes:
        basis: ``"truth"`` (the paper's metric against a known machine) or ``"measured"``.
        model, nominal: the headline figures on that basis (None if no pose converged).
        measured_model, measured_nominal: FK of the measured legs against the measured poses.
        in_sample: the samples include some the calibration used (accepted only when asked for): the
            figures are then no held-out accuracy.
        evidence: whether the held-out samples support the calibration's predicted accuracy
            (:mod:`factors.accuracy.held_out`), or None (no noise given, or no pose reached).
    """

    schema: ClassVar[type] = ValidationPublic  # the block's one definition
    where: ClassVar[str] = "validation"

    basis: str
    model: ErrorSummary | None
    nominal: ErrorSummary | None
    measured_model: MeasuredErrors
    measured_nominal: MeasuredErrors
    in_sample: bool = False
    evidence: HeldOutEvidence | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``validation`` block: the model's figures at the top level, ``nominal`` and ``measured`` beside."""
        top = self.model.to_dict() if self.model else {}
        if self.basis == "measured":
            top = self.measured_model.to_dict()
        nominal = self.nominal.to_dict() if self.nominal else {}
        if self.basis == "measured":
            nominal = self.measured_nominal.to_dict()
        return {
            **top,
            "basis": self.basis,
            "in_sample": self.in_sample,
            "nominal": nominal,
            "measured": {"model": self.measured_model.to_dict(), "nominal": self.measured_nominal.to_dict()},
            "evidence": None if self.evidence is None else self.evidence.to_dict(),
        }

    @classmethod
    def from_block(cls, block: ValidationPublic, where: str) -> Validation:
        """The block of a validated ``validation`` block (:class:`ValidationPublic`)."""
        return cls(
            basis=block.basis,
            model=ErrorSummary.from_block(block, where),
            nominal=ErrorSummary.from_block(block.nominal, f"{where}.nominal"),
            measured_model=MeasuredErrors.from_block(block.measured.model, f"{where}.measured.model"),
            measured_nominal=MeasuredErrors.from_block(block.measured.nominal, f"{where}.measured.nominal"),
            in_sample=block.in_sample,
            evidence=None if block.evidence is None else HeldOutEvidence.from_block(block.evidence),
        )


def measured_errors(model: Geometry, session: Session) -> MeasuredErrors:
    """|FK(model, measured legs) - measured pose| over a base-frame session."""
    fk = forward_kinematics(model, session.leg_lengths, initial=session.poses)
    pos, ang = pose_errors(fk.poses, session.poses)
    summary = ErrorSummary.of(pos[fk.converged], ang[fk.converged]) if fk.converged.any() else None
    return MeasuredErrors(
        summary=summary,
        unreachable_samples=tuple(int(i) for i in np.flatnonzero(~fk.converged)),
        per_sample_position_mm=tuple(float(v) for v in pos),
        per_sample_orientation_deg=tuple(float(v) for v in np.rad2deg(ang)),
    )


def to_base_frame(session: Session, registration: Registration | None) -> Session:
    """A tracker-frame session mapped into the base frame with a registration (``X M Y^-1``)."""
    if session.frame == "base":
        return session
    if registration is None:
        raise InputError("frame", "a tracker-frame validation session needs a result with a registration")
    poses = matrix_pose(registration.base_T_platform(pose_matrix(session.poses)))
    return replace(session, poses=poses, frame="base")


def shared_samples(result, session: Session) -> np.ndarray:
    """Indices of ``session``'s samples that ``result`` was calibrated on (in-sample, not held out).

    A sample is shared when its pose, mapped into the base frame as the calibration maps its own
    (tracker frame: through the result's registration), coincides with a calibration sample's to
    1e-6 mm and 1e-9 rad: re-uploads of the same measurements are caught, new ones never coincide.
    """
    if result.poses is None or (session.frame == "tracker" and result.registration is None):
        return np.zeros(0, int)
    poses = to_base_frame(session, result.registration).poses
    scale = np.array(SAME_POSE_SCALE)
    known = {tuple(row) for row in np.round(result.poses * scale).astype(np.int64)}
    keys = np.round(poses * scale).astype(np.int64)
    return np.array([k for k, row in enumerate(keys) if tuple(row) in known], dtype=int)


def check_held_out(result, session: Session, allow_in_sample: bool, field: str = "session") -> bool:
    """Whether validating ``result`` on ``session`` is in-sample; refused unless ``allow_in_sample``.

    Raises:
        InputError: naming ``field`` when samples are shared and ``allow_in_sample`` is false.
    """
    shared = shared_samples(result, session)
    if shared.size and not allow_in_sample:
        raise InputError(
            field,
            f"{shared.size} of {session.n_samples} samples (first: samples[{shared[0]}]) are samples the calibration "
            "was computed from: that is no held-out accuracy. Validate on poses measured apart from the calibration, "
            "or ask for an in-sample check explicitly (stored as in_sample)",
        )
    return bool(shared.size)


def validate_model(
    model: Geometry,
    nominal: Geometry,
    validation: Session,
    truth: Geometry | None = None,
    registration: Registration | None = None,
    terms=None,
    truth_terms=None,
    noise=None,
    predicted: tuple[float | None, float | None] = (None, None),
    noise_dof: float | None = None,
    leg_terms=None,
) -> Validation:
    """The validation block of a result: the model's figures, the nominal's beside them.

    A model with condition ``terms`` (:class:`kinematics.conditions.ConditionTerms`) is
    validated at the session's conditions (its reference conditions when the session has none).

    Args:
        model: the calibrated model.
        nominal: the model before calibration.
        validation: held-out samples (base frame, or tracker frame with ``registration``).
        truth: the true machine, when known (simulation): adds the paper's metric.
        registration: maps a tracker-frame session into the base frame.
        terms, truth_terms: condition terms of the model and of the truth (None: none).
        noise: the noise the calibration used (:class:`kinematics.session.Noise`): adds the held-out ``evidence``
            on ``predicted``, the (mm, deg) predicted mean command error (None: the figures without a verdict);
            ``noise_dof``: the redundancy a learned noise came from (None: known).
        leg_terms: the model's leg terms (:class:`kinematics.leg_terms.LegCorrection`; the session's commands sent
            in sample order), or None.
    """
    validation = to_base_frame(validation, registration)
    at_conditions = validation
    if leg_terms is not None:
        at_conditions = replace(validation, leg_lengths=leg_terms.static(validation.leg_lengths, model.length_scales))
    if terms is not None:
        c = terms.broadcast(validation.conditions, validation.n_samples)
        legs = terms.static_from_commands(model, at_conditions.leg_lengths, c)
        at_conditions = replace(validation, leg_lengths=legs)
    measured_model, measured_nominal = measured_errors(model, at_conditions), measured_errors(nominal, validation)
    evidence = None
    if noise is not None:
        evidence = held_out_evidence(model, at_conditions.leg_lengths, validation.poses, noise, *predicted, noise_dof)
    v = _figures(model, nominal, validation, truth, terms, truth_terms, measured_model, measured_nominal)
    return replace(v, evidence=evidence)


def _figures(model, nominal, validation, truth, terms, truth_terms, measured_model, measured_nominal) -> Validation:
    measured = {"measured_model": measured_model, "measured_nominal": measured_nominal}
    if truth is None:
        return Validation(basis="measured", model=measured_model.summary, nominal=measured_nominal.summary, **measured)
    q, c = validation.poses, validation.conditions
    if c is not None:
        model_fig = ErrorSummary.of(*commanded_pose_errors_at(model, terms, truth, truth_terms, q, c))
        nominal_fig = ErrorSummary.of(*commanded_pose_errors_at(nominal, None, truth, truth_terms, q, c))
    else:
        model_fig = ErrorSummary.of(*commanded_pose_errors(model, truth, q))
        nominal_fig = ErrorSummary.of(*commanded_pose_errors(nominal, truth, q))
    return Validation(basis="truth", model=model_fig, nominal=nominal_fig, **measured)
