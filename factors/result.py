"""Typed calibration results and their documents (mm, deg at the document edge).

:class:`CalibrationResult` is what :func:`factors.solver.calibrate` returns and
what every consumer (validation, drift, report, REST, CLI) takes; ``to_dict``
gives the Result document (docs/formats.md) and ``from_dict`` reads one back
(round trip tested). Arrays keep their units: parameters mm (``ds``
dimensionless), covariances mm^2, registration tangents [rad, mm].
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from factors.options import CalibrationOptions
from factors.robust import OUTLIER_NORM_6D
from kinematics import __version__
from kinematics.errors import InputError
from kinematics.geometry import Geometry
from kinematics.parameters import ParameterLayout
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg
from kinematics.transforms import matrix_pose, pose_matrix

POSE_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
CORRELATION_WARNING = 0.9


def _array(doc: Any, key: str, where: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    try:
        value = np.array([np.nan if v is None else v for v in doc[key]], dtype=float)
    except (KeyError, TypeError, ValueError):
        try:
            value = np.array(doc[key], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}.{key}", "missing or not numbers") from None
    if shape is not None and value.shape != shape:
        raise InputError(f"{where}.{key}", f"expected shape {list(shape)}, got {list(value.shape)}")
    return value


def _matrix(doc: Any, key: str, where: str, n: int) -> np.ndarray:
    try:
        rows = doc[key]
        value = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}.{key}", f"expected a {n} x {n} matrix") from None
    if value.shape != (n, n):
        raise InputError(f"{where}.{key}", f"expected a {n} x {n} matrix, got {list(value.shape)}")
    return value


def _pose_doc(T: np.ndarray) -> list[float]:
    return poses_rad_to_deg(matrix_pose(T)).tolist()


def _pose_from_doc(value: Any, where: str) -> np.ndarray:
    try:
        q = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(where, "expected [x, y, z, roll, pitch, yaw] in mm and deg") from None
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise InputError(where, "expected 6 finite numbers [x, y, z, roll, pitch, yaw] in mm and deg")
    return pose_matrix(poses_deg_to_rad(q))


@dataclass(frozen=True)
class Registration:
    """Where a tracker stood: the registration of a tracker-frame calibration (or re-registration).

    Attributes:
        base_T_tracker: (4, 4) the tracker frame in the base frame (mm).
        platform_T_target: (4, 4) the target frame in the platform frame (mm).
        base_T_tracker_covariance, platform_T_target_covariance: (6, 6) in GTSAM's tangent
            order [rotation (rad), translation (mm)].
        gauge: how the base and platform frames are defined.
        initial_base_T_tracker: (4, 4) the hand-eye start, or None.
    """

    base_T_tracker: np.ndarray
    platform_T_target: np.ndarray
    base_T_tracker_covariance: np.ndarray
    platform_T_target_covariance: np.ndarray
    gauge: str
    initial_base_T_tracker: np.ndarray | None = None

    def base_T_platform(self, tracker_T_target: np.ndarray) -> np.ndarray:
        """(N, 4, 4) platform poses in the base frame of (N, 4, 4) tracker measurements: ``X M Y^-1``."""
        from kinematics.transforms import invert

        return self.base_T_tracker @ tracker_T_target @ invert(self.platform_T_target)

    def to_dict(self) -> dict[str, Any]:
        """The ``registration`` block (poses as [x, y, z, roll, pitch, yaw] in mm and deg)."""
        doc: dict[str, Any] = {
            "frame": "tracker",
            "gauge": self.gauge,
            "base_T_tracker": _pose_doc(self.base_T_tracker),
            "platform_T_target": _pose_doc(self.platform_T_target),
            "base_T_tracker_covariance": self.base_T_tracker_covariance.tolist(),
            "platform_T_target_covariance": self.platform_T_target_covariance.tolist(),
        }
        if self.initial_base_T_tracker is not None:
            doc["initial_base_T_tracker"] = _pose_doc(self.initial_base_T_tracker)
        return doc

    @classmethod
    def from_dict(cls, doc: Any, where: str = "registration") -> Registration:
        """Read a ``registration`` block.

        Raises:
            InputError: naming the field on a missing or malformed value.
        """
        if not isinstance(doc, dict):
            raise InputError(where, "expected a registration object")
        initial = doc.get("initial_base_T_tracker")
        return cls(
            base_T_tracker=_pose_from_doc(doc.get("base_T_tracker"), f"{where}.base_T_tracker"),
            platform_T_target=_pose_from_doc(doc.get("platform_T_target"), f"{where}.platform_T_target"),
            base_T_tracker_covariance=_matrix(doc, "base_T_tracker_covariance", where, 6),
            platform_T_target_covariance=_matrix(doc, "platform_T_target_covariance", where, 6),
            gauge=str(doc.get("gauge", "")),
            initial_base_T_tracker=None
            if initial is None
            else _pose_from_doc(initial, f"{where}.initial_base_T_tracker"),
        )


@dataclass(frozen=True)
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
            float(np.mean(position_mm)),
            float(np.max(position_mm)),
            float(np.mean(deg)),
            float(np.max(deg)),
            int(np.size(position_mm)),
        )

    def to_dict(self) -> dict[str, Any]:
        """``{"position_mm": {mean, max}, "orientation_deg": {mean, max}, "n_poses"}``."""
        return {
            "position_mm": {"mean": self.position_mean_mm, "max": self.position_max_mm},
            "orientation_deg": {"mean": self.orientation_mean_deg, "max": self.orientation_max_deg},
            "n_poses": self.n_poses,
        }

    @classmethod
    def from_dict(cls, doc: Any, where: str) -> ErrorSummary:
        """Read an error summary."""
        try:
            return cls(
                float(doc["position_mm"]["mean"]),
                float(doc["position_mm"]["max"]),
                float(doc["orientation_deg"]["mean"]),
                float(doc["orientation_deg"]["max"]),
                int(doc.get("n_poses", 0)),
            )
        except (KeyError, TypeError, ValueError):
            raise InputError(where, "expected {position_mm: {mean, max}, orientation_deg: {mean, max}}") from None


@dataclass(frozen=True)
class MeasuredErrors:
    """FK of the measured legs against the measured poses: a summary (None if nothing converged)."""

    summary: ErrorSummary | None
    unreachable_samples: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The summary's fields plus ``unreachable_samples``."""
        out = self.summary.to_dict() if self.summary else {}
        return {**out, "unreachable_samples": list(self.unreachable_samples)}

    @classmethod
    def from_dict(cls, doc: Any, where: str) -> MeasuredErrors:
        """Read a measured-errors block."""
        if not isinstance(doc, dict):
            raise InputError(where, "expected an object")
        summary = ErrorSummary.from_dict(doc, where) if "position_mm" in doc else None
        return cls(summary, tuple(int(i) for i in doc.get("unreachable_samples", [])))


@dataclass(frozen=True)
class Validation:
    """Accuracy of a model on held-out samples, the nominal's beside it.

    Attributes:
        basis: ``"truth"`` (the paper's metric against a known machine) or ``"measured"``.
        model, nominal: the headline figures on that basis (None if no pose converged).
        measured_model, measured_nominal: FK of the measured legs against the measured poses.
    """

    basis: str
    model: ErrorSummary | None
    nominal: ErrorSummary | None
    measured_model: MeasuredErrors
    measured_nominal: MeasuredErrors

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
            "nominal": nominal,
            "measured": {"model": self.measured_model.to_dict(), "nominal": self.measured_nominal.to_dict()},
        }

    @classmethod
    def from_dict(cls, doc: Any, where: str = "validation") -> Validation:
        """Read a ``validation`` block."""
        if not isinstance(doc, dict) or "basis" not in doc:
            raise InputError(where, "expected a validation object with a basis")
        measured = doc.get("measured") or {}
        model = ErrorSummary.from_dict(doc, where) if "position_mm" in doc else None
        nominal_doc = doc.get("nominal") or {}
        nominal = ErrorSummary.from_dict(nominal_doc, f"{where}.nominal") if "position_mm" in nominal_doc else None
        return cls(
            str(doc["basis"]),
            model,
            nominal,
            MeasuredErrors.from_dict(measured.get("model", {}), f"{where}.measured.model"),
            MeasuredErrors.from_dict(measured.get("nominal", {}), f"{where}.measured.nominal"),
        )


@dataclass
class CalibrationResult:
    """Everything :func:`factors.solver.calibrate` found.

    Attributes:
        nominal, model: geometries before and after.
        layout: the parameter layout (42 or 48 parameters).
        theta: (n,) parameters, mm (``ds`` dimensionless).
        covariance: (n, n) mm^2 (NaN where unavailable).
        weights: (N, 6) per-component robust weights of the final solve.
        leg_residuals_mm: (N, 6) raw leg residuals at the solution.
        whitened_residuals: (N, 6) at the solution, unweighted.
        converged, iterations, final_error: of the final LM solve.
        variance_factor: a-posteriori sigma0^2 of the kept components (NaN without redundancy).
        identifiability: see :func:`factors.identifiability.identifiability`.
        warnings: human-readable warnings.
        options: the options used.
        timings_s: wall time per stage.
        validation: accuracy on held-out samples, when computed.
        covariance_method: how the covariance was computed.
        stage_iterations: iterations per stage.
        registration: base_T_tracker and platform_T_target for tracker-frame data.
        software_version: of the subcal that computed it.
    """

    nominal: Geometry
    model: Geometry
    theta: np.ndarray
    covariance: np.ndarray
    weights: np.ndarray
    leg_residuals_mm: np.ndarray
    whitened_residuals: np.ndarray
    converged: bool
    iterations: int
    final_error: float
    variance_factor: float
    identifiability: dict[str, Any]
    warnings: list[str]
    options: CalibrationOptions
    timings_s: dict[str, float] = field(default_factory=dict)
    validation: Validation | None = None
    covariance_method: str = "gtsam.Marginals"
    stage_iterations: dict[str, int] = field(default_factory=dict)
    registration: Registration | None = None
    layout: ParameterLayout = field(default_factory=ParameterLayout)
    software_version: str = __version__

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in order."""
        return self.layout.names

    @property
    def n_params(self) -> int:
        """Number of parameters."""
        return self.layout.n_params

    @property
    def std(self) -> np.ndarray:
        """(n,) 1-sigma parameter uncertainties, mm."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        """(n, n) correlation matrix."""
        s = self.std
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(s, s)

    def correlation_warnings(self, threshold: float = CORRELATION_WARNING) -> list[dict[str, Any]]:
        """Parameter pairs with |r| above ``threshold``."""
        r = self.correlation
        i, j = np.nonzero(np.triu(np.abs(np.nan_to_num(r)) > threshold, k=1))
        return [
            {"a": self.names[a], "b": self.names[b], "r": round(float(r[a, b]), 4)} for a, b in zip(i, j, strict=True)
        ]

    @property
    def outliers(self) -> np.ndarray:
        """(N,) samples whose whitened 6-D norm exceeds the 99.9 % chi(6) quantile."""
        return np.linalg.norm(self.whitened_residuals, axis=1) > OUTLIER_NORM_6D

    def sample_reports(self) -> list[dict[str, Any]]:
        """Per-sample weight, outlier flag, residuals (the ``samples`` block)."""
        norms = np.linalg.norm(self.whitened_residuals, axis=1)
        outliers = self.outliers
        out = []
        for n in range(self.weights.shape[0]):
            rejected = [POSE_COMPONENTS[k] for k in range(6) if self.weights[n, k] == 0.0]
            out.append(
                {
                    "index": n,
                    "weight": float(np.mean(self.weights[n])),
                    "outlier": bool(outliers[n]),
                    "residual_mm": self.leg_residuals_mm[n].tolist(),
                    "whitened_norm": float(norms[n]),
                    "whitened_residual": self.whitened_residuals[n].tolist(),
                    "component_weights": self.weights[n].tolist(),
                    "rejected_components": rejected,
                }
            )
        return out

    def with_validation(self, validation: Validation | None) -> CalibrationResult:
        """A copy with the validation block set."""
        return replace(self, validation=validation)

    def to_dict(self) -> dict[str, Any]:
        """The Result document (mm, deg); non-finite numbers appear as NaN (sanitise before JSON)."""
        doc = {
            "model": self.model.to_dict(),
            "nominal": self.nominal.to_dict(),
            "parameters": [
                {"name": name, "value": float(v), "std": float(s)}
                for name, v, s in zip(self.names, self.theta, self.std, strict=True)
            ],
            "covariance": self.covariance.tolist(),
            "covariance_method": self.covariance_method,
            "correlation_warnings": self.correlation_warnings(),
            "converged": self.converged,
            "iterations": self.iterations,
            "stage_iterations": self.stage_iterations,
            **({"registration": self.registration.to_dict()} if self.registration else {}),
            "final_error": self.final_error,
            "variance_factor": self.variance_factor,
            "samples": self.sample_reports(),
            "identifiability": self.identifiability,
            "validation": self.validation.to_dict() if self.validation else None,
            "warnings": self.warnings,
            "method": self.options.method,
            "options": self.options.to_dict(),
            "timings_s": self.timings_s,
            "software": {"name": "subcal", "version": self.software_version},
        }
        return doc

    @classmethod
    def from_dict(cls, doc: Any, where: str = "") -> CalibrationResult:
        """Read a Result document (as written by :meth:`to_dict`, JSON nulls for NaN).

        Raises:
            InputError: naming the field when it is not a Result document.
        """
        prefix = f"{where}." if where else ""
        if not isinstance(doc, dict) or "parameters" not in doc or "covariance" not in doc:
            raise InputError(where, "not a calibration Result document (parameters, covariance, nominal)")
        try:
            names = [p["name"] for p in doc["parameters"]]
            theta = np.array([np.nan if p["value"] is None else p["value"] for p in doc["parameters"]], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{prefix}parameters", "expected [{name, value, std}]") from None
        layout = ParameterLayout.from_names(names, f"{prefix}parameters")
        n = layout.n_params
        covariance = _matrix(doc, "covariance", where or "result", n)
        samples = doc.get("samples") or []
        try:
            weights = np.array([s["component_weights"] for s in samples], dtype=float).reshape(-1, 6)
            residuals = np.array([s["residual_mm"] for s in samples], dtype=float).reshape(-1, 6)
            whitened = np.array([s.get("whitened_residual", [np.nan] * 6) for s in samples], dtype=float).reshape(-1, 6)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{prefix}samples", "expected per-sample component_weights and residual_mm") from None
        options_doc = dict(doc.get("options") or {})
        options = CalibrationOptions.from_dict(options_doc, f"{prefix}options")
        registration = doc.get("registration")
        validation = doc.get("validation")

        def number(key: str) -> float:
            value = doc.get(key)
            return float("nan") if value is None else float(value)

        return cls(
            nominal=Geometry.from_dict(doc.get("nominal"), f"{prefix}nominal"),
            model=Geometry.from_dict(doc.get("model"), f"{prefix}model"),
            theta=theta,
            covariance=covariance,
            weights=weights,
            leg_residuals_mm=residuals,
            whitened_residuals=whitened,
            converged=bool(doc.get("converged")),
            iterations=int(doc.get("iterations") or 0),
            final_error=number("final_error"),
            variance_factor=number("variance_factor"),
            identifiability=dict(doc.get("identifiability") or {}),
            warnings=list(doc.get("warnings") or []),
            options=options,
            timings_s=dict(doc.get("timings_s") or {}),
            validation=None if validation is None else Validation.from_dict(validation, f"{prefix}validation"),
            covariance_method=str(doc.get("covariance_method", "")),
            stage_iterations=dict(doc.get("stage_iterations") or {}),
            registration=None
            if registration is None
            else Registration.from_dict(registration, f"{prefix}registration"),
            layout=layout,
            software_version=str((doc.get("software") or {}).get("version", "")),
        )
