"""The drift document's schema (docs/formats.md): its one definition.

:meth:`factors.drift.compare.Drift.to_dict` writes it, the REST answer (``app.api.schemas.operations.DriftPublic``
adds the two calibrations' ids) and OpenAPI describe it; unknown fields are refused, so that a field the writer
adds without the schema fails its test (tests/factors/drift/test_drift.py).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class Document(BaseModel):
    """Base of the drift document's models: every field named here (the writer and the schema agree)."""

    model_config = ConfigDict(extra="forbid")


class DriftParameter(Document):
    """One parameter's change between two calibrations (mm)."""

    name: str
    a: float
    b: float
    difference: float
    std: float
    z: float
    significant: bool


class DriftDocument(Document):
    """The drift document of two calibrations of one actuator (``subcal compare``, ``GET .../drift``)."""

    changed: bool = Field(
        description="a significant command change above the practical threshold, both models describing their data"
    )
    cannot_tell: bool = Field(False, description="a calibration's model does not describe its data: no verdict")
    cannot_tell_reasons: list[str] = Field(default_factory=list, description="which calibration, and why")
    verdict: str = Field(description="one sentence: changed, no change or cannot tell, and why")
    significant_change: bool = Field(description="the joint test rejects 'the commands did not change' at 1 %")
    above_threshold: bool = Field(description="the mean commanded-pose change exceeds the practical threshold")
    practical_threshold: dict[str, Any] = Field(description="position_mm, orientation_deg and their basis")
    comparison: dict[str, Any] = Field(description="frame conventions and what the comparison is made on")
    mahalanobis: float
    mahalanobis_squared: float
    dof: int
    p_value: float
    z_threshold: float
    significant: list[str] = Field(description="single parameters beyond z_threshold (same frame convention only)")
    parameters: list[DriftParameter] = Field(description="per parameter (same frame convention only)")
    attribution: dict[str, Any] | None = Field(None, description="the leg whose offset explains the change best")
    legs: list[dict[str, Any]] = Field(default_factory=list, description="per-leg likelihood-ratio tests")
    directions: list[dict[str, Any]] = Field(default_factory=list, description="best-determined combinations")
    command_change: dict[str, Any] | None = Field(None, description="the change as command error over the workspace")
