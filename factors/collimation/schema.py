"""The collimation model document's schema (docs/collimation.md): one pydantic model per block.

The one definition of the format: the REST response (``app/api/schemas/collimations.py``) and the reader
(:meth:`factors.collimation.model.CollimationModel.from_dict`, through
:func:`factors.result.schema.read_block`) use it; :meth:`~factors.collimation.model.CollimationModel.to_dict`
writes it (a round-trip test validates real models against it). Extra fields are allowed (documents of a newer
version still read); the fields a later version added have the defaults older documents imply.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from factors.collimation.data import AXES
from factors.result.schema import Number, Open

FORMAT = "subcal-collimation/1"
TERMS = ("1", "sin_el", "cos_el", "T", "sin_2el", "cos_2el", "time")

TermName = Literal[TERMS]
AxisName = Literal[AXES]


class AxisFitPublic(Open):
    """One axis's fit: its basis terms, their coefficients (axis unit per term unit) and covariance."""

    terms: list[TermName] = Field(min_length=1, description="the basis terms (docs/collimation.md)")
    coefficients: dict[str, Number] = Field(description="per term, the axis's unit per the term's")
    standard_errors: dict[str, Number] = Field({}, description="per term, 1 sigma")
    correlation: list[list[Number]] = Field([], description="of the coefficients, in the terms' order")
    covariance: list[list[Number]] = Field(description="of the coefficients, in the terms' order")
    scale: Number = Field(description="residual 1-sigma of the kept rows, the axis's unit")
    cv_scale: Number = Field(description="the residual 1-sigma the held-out rows show")
    prediction_scale: Number = Field(None, description="the larger of scale and cv_scale: what a prediction carries")
    residual_rms: Number = Field(description="residual RMS of the kept rows")
    adequacy: dict[str, Any] = Field({}, description="lag1_autocorrelation, lag1_p, cv_chi2, cv_dof, cv_p")
    candidates: list[dict[str, Any]] | None = Field(None, description="with --terms auto: each candidate")
    alternative: dict[str, Any] | None = Field(
        None, description="temperature and time confounded: the fit with the other of the two (terms, coefficients)"
    )

    @model_validator(mode="after")
    def _one_coefficient_per_term(self) -> AxisFitPublic:
        missing = [t for t in self.terms if t not in self.coefficients]
        if missing:
            raise ValueError(f"coefficients: missing the terms {missing}")
        p = len(self.terms)
        if len(self.covariance) != p or any(len(row) != p for row in self.covariance):
            raise ValueError(f"covariance: expected {p} x {p} (the terms'), got {len(self.covariance)} rows")
        return self


class CollimationModelPublic(Open):
    """A collimation model document (written by ``subcal collimation fit``)."""

    format: Literal[FORMAT] = Field(description="the document's format and version")
    n_rows: int = Field(ge=0, description="rows in the data")
    outliers: list[int] = Field(description="0-based row indices (file order) set aside whole")
    outlier_threshold: Number = Field(None, description="the robust threshold rows were set aside beyond")
    axes: dict[AxisName, AxisFitPublic] = Field(description="each fitted axis")
    ranges: dict[str, list[float]] = Field(description="elevation_deg, temperature_c (and time_days) of the kept rows")
    time_origin_s: float | None = Field(None, description="seconds of time 0 of the time term")
    temperature_time_r: float | None = Field(None, description="temperature and time's correlation, kept rows")
    confounded: bool = Field(description="that correlation beyond |r| = 0.8")
    model_adequate: bool
    reasons: list[str] = Field([], description="the adequacy tests that failed, each naming its axis")
    warnings: list[str] = Field([], description="sentences for the operator")
