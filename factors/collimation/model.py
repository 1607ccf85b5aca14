"""A fitted collimation model: per pose axis, a linear combination of basis terms of elevation, temperature and
time, with its covariance, and the prediction with its 1-sigma (docs/collimation.md).

Basis terms (:data:`factors.collimation.schema.TERMS`): ``1``, ``sin_el``, ``cos_el``, ``T`` (C), ``sin_2el``,
``cos_2el``, ``time`` (days since the model's ``time_origin_s``). A coefficient's unit is the axis's (mm or deg)
per unit of its term. The document's format is :mod:`factors.collimation.schema`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from factors.collimation.data import AXES
from factors.collimation.schema import FORMAT, AxisFitPublic, CollimationModelPublic
from factors.result.reader import ReadsBlock
from factors.result.schema import number
from kinematics.errors import InputError

DEFAULT_TERMS = ("1", "sin_el", "cos_el", "T")
BASE_TERMS = ("1", "sin_el", "cos_el")  # in every model --terms auto tries
DAY_S = 86400.0


def basis(terms: tuple[str, ...], elevation_deg, temperature_c, time_days=None) -> np.ndarray:
    """(N, len(terms)) design matrix at elevations (deg), temperatures (C) and times (days since the origin).

    Raises:
        InputError: a ``time`` term without times.
    """
    el = np.deg2rad(np.atleast_1d(np.asarray(elevation_deg, dtype=float)))
    T = np.broadcast_to(np.asarray(temperature_c, dtype=float), el.shape)
    columns = {
        "1": lambda: np.ones_like(el),
        "sin_el": lambda: np.sin(el),
        "cos_el": lambda: np.cos(el),
        "T": lambda: T,
        "sin_2el": lambda: np.sin(2 * el),
        "cos_2el": lambda: np.cos(2 * el),
        "time": lambda: _times(time_days, el.shape),
    }
    return np.column_stack([columns[t]() for t in terms])


def _times(time_days, shape) -> np.ndarray:
    if time_days is None:
        raise InputError("time", "the model has a time term (a drift): give the time of the prediction")
    return np.broadcast_to(np.asarray(time_days, dtype=float), shape)


@dataclass(frozen=True, kw_only=True)
class AxisFit:
    """One axis's fit.

    Attributes:
        terms: the basis terms.
        coefficients: (p,) axis unit per term unit.
        covariance: (p, p) of the coefficients.
        scale: residual 1-sigma of the kept rows (axis unit), ``sqrt(RSS / (n - p))``.
        cv_scale: the residual 1-sigma held-out rows show (cross-validation, leverage removed).
        rms: residual RMS of the kept rows.
        adequacy: ``{"lag1_autocorrelation", "lag1_p", "cv_chi2", "cv_dof", "cv_p"}``.
        candidates: with ``--terms auto``: each candidate's ``{"terms", "cv_rms"}`` and which was chosen.
        alternative: when temperature and time are confounded and only one of them is a term, the fit with the
            other instead (``{"terms", "coefficients"}``): the prediction widens by the two's disagreement.
    """

    terms: tuple[str, ...]
    coefficients: np.ndarray
    covariance: np.ndarray
    scale: float
    cv_scale: float
    rms: float
    adequacy: dict[str, float]
    candidates: list[dict[str, Any]] | None = None
    alternative: dict[str, Any] | None = None

    @property
    def prediction_scale(self) -> float:
        """The residual 1-sigma a prediction carries: the larger of the fit's and the held-out rows'."""
        return max(self.scale, self.cv_scale)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (the model document's ``axes[name]``)."""
        std = np.sqrt(np.diag(self.covariance))
        with np.errstate(invalid="ignore", divide="ignore"):
            correlation = self.covariance / np.outer(std, std)
        out = {
            "terms": list(self.terms),
            "coefficients": dict(zip(self.terms, self.coefficients.tolist(), strict=True)),
            "standard_errors": dict(zip(self.terms, std.tolist(), strict=True)),
            "correlation": np.round(correlation, 6).tolist(),
            "covariance": self.covariance.tolist(),
            "scale": self.scale,
            "cv_scale": self.cv_scale,
            "prediction_scale": self.prediction_scale,
            "residual_rms": self.rms,
            "adequacy": self.adequacy,
        }
        if self.candidates is not None:
            out["candidates"] = self.candidates
        if self.alternative is not None:
            out["alternative"] = self.alternative
        return out

    @classmethod
    def from_block(cls, block: AxisFitPublic) -> AxisFit:
        """Read a validated ``axes[name]`` block (:class:`factors.collimation.schema.AxisFitPublic`)."""
        terms = tuple(block.terms)
        return cls(
            terms=terms,
            coefficients=np.array([number(block.coefficients[t]) for t in terms]),
            covariance=np.array([[number(v) for v in row] for row in block.covariance]),
            scale=number(block.scale),
            cv_scale=number(block.cv_scale),
            rms=number(block.residual_rms),
            adequacy=dict(block.adequacy),
            candidates=block.candidates,
            alternative=block.alternative,
        )


@dataclass(frozen=True, kw_only=True)
class CollimationModel(ReadsBlock):
    """The fitted model of every axis, with what the data covered and what was judged.

    Attributes:
        axes: axis name -> its fit, in :data:`factors.collimation.data.AXES` order.
        n_rows: rows in the data; ``outliers``: 0-based row indices (file order) set aside whole.
        ranges: ``{"elevation_deg": [lo, hi], "temperature_c": [lo, hi], "time_days": [lo, hi]?}`` of the kept rows.
        time_origin_s: seconds of time 0 of the ``time`` term (the earliest row), or None without times.
        temperature_time_r: correlation of temperature and time over the kept rows (None without times).
        confounded: whether it exceeds :data:`factors.thresholds.CONFOUNDING_R`.
        model_adequate: the adequacy tests all passed; ``reasons``: the failed ones, each naming its axis.
        warnings: sentences for the operator.
    """

    schema: ClassVar[type] = CollimationModelPublic  # the block's one definition
    where: ClassVar[str] = "collimation"

    axes: dict[str, AxisFit]
    n_rows: int
    outliers: list[int]
    ranges: dict[str, list[float]]
    time_origin_s: float | None
    temperature_time_r: float | None
    confounded: bool
    model_adequate: bool
    reasons: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    outlier_threshold: float = float("nan")

    def design(self, axis: str, elevation_deg, temperature_c, time_s=None) -> np.ndarray:
        """(M, p) basis of ``axis`` at M points (deg, C, seconds or None)."""
        return basis(self.axes[axis].terms, elevation_deg, temperature_c, self._days(time_s))

    def _days(self, time_s):
        if time_s is None:
            if self.time_origin_s is None or "time_days" not in self.ranges:
                return None
            return self.ranges["time_days"][1]  # the end of the data: said in the prediction's warnings
        if self.time_origin_s is None:
            return None
        return (np.asarray(time_s, dtype=float) - self.time_origin_s) / DAY_S

    def predict(self, elevation_deg, temperature_c, time_s=None) -> tuple[dict[str, dict[str, np.ndarray]], list[str]]:
        """Predicted pose components at M points: ``{axis: {"value": (M,), "sigma": (M,), "sigma_mean": (M,)}}``
        (axis units; ``sigma`` of one collimation at that point, ``sigma_mean`` the mean's: the coefficients' part and,
        confounded, the two readings' disagreement, without a single solution's scatter) and
        warnings (outside the fitted ranges, the time assumed, the confounding)."""
        out = {}
        for axis, fit in self.axes.items():
            X = self.design(axis, elevation_deg, temperature_c, time_s)
            value = X @ fit.coefficients
            mean_var = np.einsum("mp,pq,mq->m", X, fit.covariance, X)
            var = mean_var + fit.prediction_scale**2
            if fit.alternative is not None:  # temperature and time confounded: the two readings' disagreement
                terms = tuple(fit.alternative["terms"])
                Xa = basis(terms, elevation_deg, temperature_c, self._days(time_s))
                other = Xa @ np.array([fit.alternative["coefficients"][t] for t in terms])
                var, mean_var = var + (value - other) ** 2, mean_var + (value - other) ** 2
            out[axis] = {"value": value, "sigma": np.sqrt(var), "sigma_mean": np.sqrt(mean_var)}
        return out, self._prediction_warnings(elevation_deg, temperature_c, time_s)

    def _prediction_warnings(self, elevation_deg, temperature_c, time_s) -> list[str]:
        warnings = []
        for name, values, unit in (("elevation_deg", elevation_deg, "deg"), ("temperature_c", temperature_c, "C")):
            lo, hi = self.ranges[name]
            v = np.atleast_1d(np.asarray(values, dtype=float))
            if np.any((v < lo) | (v > hi)):
                warnings.append(f"{name} outside the fitted range [{lo:g}, {hi:g}] {unit}: an extrapolation")
        uses_time = any("time" in f.terms or f.alternative is not None for f in self.axes.values())
        if uses_time and time_s is None and "time_days" in self.ranges:
            warnings.append("no time given: predicted at the end of the data (the time term's last value)")
        if self.confounded:
            warnings.append(CONFOUNDED_WARNING.format(r=self.temperature_time_r))
        return warnings

    def to_dict(self) -> dict[str, Any]:
        """The model document (docs/collimation.md)."""
        return {
            "format": FORMAT,
            "n_rows": self.n_rows,
            "outliers": self.outliers,
            "outlier_threshold": self.outlier_threshold,
            "axes": {name: fit.to_dict() for name, fit in self.axes.items()},
            "ranges": self.ranges,
            "time_origin_s": self.time_origin_s,
            "temperature_time_r": self.temperature_time_r,
            "confounded": self.confounded,
            "model_adequate": self.model_adequate,
            "reasons": self.reasons,
            "warnings": self.warnings,
        }

    @classmethod
    def from_dict(cls, doc: Any, where: str | None = None) -> CollimationModel:
        """A model document (:meth:`factors.result.reader.ReadsBlock.from_dict`), refused whole when it is another
        kind of document (its ``format``)."""
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise InputError(where or cls.where, "not a collimation model (written by subcal collimation fit)")
        return super().from_dict(doc, where)

    @classmethod
    def from_block(cls, block: CollimationModelPublic, where: str) -> CollimationModel:
        """The block of a validated ``collimation`` block (:class:`CollimationModelPublic`)."""
        return cls(
            axes={a: AxisFit.from_block(block.axes[a]) for a in AXES if a in block.axes},
            n_rows=block.n_rows,
            outliers=list(block.outliers),
            ranges=dict(block.ranges),
            time_origin_s=block.time_origin_s,
            temperature_time_r=block.temperature_time_r,
            confounded=block.confounded,
            model_adequate=block.model_adequate,
            reasons=list(block.reasons),
            warnings=list(block.warnings),
            outlier_threshold=number(block.outlier_threshold),
        )


CONFOUNDED_WARNING = (
    "temperature and time are correlated in these rows (r = {r:.2f}): the temperature coefficient cannot be told "
    "from a drift in time; the prediction's 1-sigma includes the disagreement of the two readings"
)
