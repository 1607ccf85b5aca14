"""The ``accuracy`` block of a Result: what command accuracy to expect, and on what grounds (docs/formats.md).

Computed by :mod:`factors.accuracy.adequacy`; read and written here (mm and deg at the
document edge, ``null`` where a figure is not available).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from factors.result.reader import ReadsBlock
from factors.result.schema import AccuracyPublic


def _number(value: Any) -> float | None:
    return None if value is None or not math.isfinite(float(value)) else float(value)


@dataclass(frozen=True, kw_only=True)
class Accuracy(ReadsBlock):
    """The accuracy claim.

    Attributes:
        covariance_position_mm, covariance_orientation_deg: mean command error over the declared workspace that
            the covariance predicts (within the calibrated conditions for a model with terms; modulo a re-framing
            for tracker-frame data), or None.
        covariance_basis: how that was computed.
        cross_validated_position_mm, cross_validated_orientation_deg: the refits' RMS prediction error on held-out
            data with the noise removed (:mod:`factors.accuracy.cross_validation`), or None.
        cross_validation: its details (basis, folds, chi2, dof, p-value, model error), or None.
        predicted_position_mm, predicted_orientation_deg: what you will get: the covariance prediction widened by
            the model error the checks reveal and the declared sources self-calibration cannot see; never smaller
            than the covariance prediction.
        predicted_basis: what the prediction is made of.
        model_adequate: True (no check found an unmodelled effect), False, or None (no check could run).
        reasons: one sentence each: why not adequate, what could not be checked.
        tests: every structure test with its p-value (:mod:`factors.accuracy.structure_tests`).
        unseen: sources declared by the session that the data cannot reveal, and their share (mm).
        repeatability_mm: the machine's share of the prediction (mean position error every command carries), when
            the declared noise is the instrument's trusted spec and the data scatter more; else None.
        repeatability: what the learned noise's excess means (:mod:`factors.accuracy.repeatability`), or None.
        requirement: the use's required mean command position error and whether the prediction meets it
            (``{"required_position_mm", "meets", "statement"}``; ``meets`` None when nothing was predicted), or None
            when no requirement was declared. A separate answer from ``usable``: a usable model may not meet it.
    """

    schema: ClassVar[type] = AccuracyPublic  # the block's one definition
    where: ClassVar[str] = "accuracy"

    covariance_position_mm: float | None
    covariance_orientation_deg: float | None
    covariance_basis: str
    cross_validated_position_mm: float | None
    cross_validated_orientation_deg: float | None
    cross_validation: dict[str, Any] | None
    predicted_position_mm: float | None
    predicted_orientation_deg: float | None
    predicted_basis: str
    model_adequate: bool | None
    reasons: tuple[str, ...] = ()
    tests: tuple[dict[str, Any], ...] = ()
    unseen: dict[str, float] = field(default_factory=dict)
    requirement: dict[str, Any] | None = None
    repeatability_mm: float | None = None
    repeatability: dict[str, Any] | None = None

    @classmethod
    def unchecked(cls, reason: str) -> Accuracy:
        """The block of a calibration whose checks could not run: no figure, ``model_adequate`` None, ``reason``."""
        return cls(
            covariance_position_mm=None,
            covariance_orientation_deg=None,
            covariance_basis="",
            cross_validated_position_mm=None,
            cross_validated_orientation_deg=None,
            cross_validation=None,
            predicted_position_mm=None,
            predicted_orientation_deg=None,
            predicted_basis="",
            model_adequate=None,
            reasons=(reason,),
        )

    def against(self, required_mm: float | None) -> Accuracy:
        """This block with its ``requirement`` verdict for ``required_mm`` (mm; None: no requirement)."""
        if required_mm is None:
            return replace(self, requirement=None)
        predicted = self.predicted_position_mm
        if predicted is None:
            meets, statement = None, f"cannot tell whether it meets the required {required_mm:g} mm: no prediction"
        elif predicted <= required_mm:
            meets, statement = True, f"meets the required {required_mm:g} mm (predicted {predicted:.2g})"
        else:
            meets, statement = False, f"does not meet the required {required_mm:g} mm (predicted {predicted:.2g})"
        return replace(self, requirement={"required_position_mm": required_mm, "meets": meets, "statement": statement})

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "covariance_position_mm": _number(self.covariance_position_mm),
            "covariance_orientation_deg": _number(self.covariance_orientation_deg),
            "covariance_basis": self.covariance_basis,
            "cross_validated_position_mm": _number(self.cross_validated_position_mm),
            "cross_validated_orientation_deg": _number(self.cross_validated_orientation_deg),
            "cross_validation": self.cross_validation,
            "predicted_position_mm": _number(self.predicted_position_mm),
            "predicted_orientation_deg": _number(self.predicted_orientation_deg),
            "predicted_basis": self.predicted_basis,
            "model_adequate": self.model_adequate,
            "reasons": list(self.reasons),
            "tests": [dict(t) for t in self.tests],
            "unseen": dict(self.unseen),
            "requirement": self.requirement,
            "repeatability_mm": _number(self.repeatability_mm),
            "repeatability": self.repeatability,
        }

    @classmethod
    def from_block(cls, block: AccuracyPublic, where: str) -> Accuracy:
        """The block of a validated ``accuracy`` block (:class:`AccuracyPublic`)."""
        numbers = ("covariance_position_mm", "covariance_orientation_deg", "cross_validated_position_mm")
        numbers += ("cross_validated_orientation_deg", "predicted_position_mm", "predicted_orientation_deg")
        numbers += ("repeatability_mm",)
        return cls(
            **{k: _number(getattr(block, k)) for k in numbers},
            covariance_basis=block.covariance_basis,
            cross_validation=block.cross_validation,
            predicted_basis=block.predicted_basis,
            model_adequate=block.model_adequate,
            reasons=tuple(block.reasons),
            tests=tuple(t.model_dump() for t in block.tests),
            unseen=dict(block.unseen),
            requirement=block.requirement,  # absent in documents of earlier versions
            repeatability=block.repeatability,
        )
