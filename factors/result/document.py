"""Typed calibration results and their documents (mm, deg at the document edge).

:class:`CalibrationResult` is what :func:`factors.solve.pipeline.calibrate` returns and
what every consumer (validation, drift, report, REST, CLI) takes; ``to_dict``
gives the Result document (docs/formats.md) and ``from_dict`` reads one back
(round trip tested). Arrays keep their units: parameters mm (``ds``
dimensionless), covariances mm^2, registration tangents [rad, mm].
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from factors.accuracy.block import Accuracy
from factors.options import CalibrationOptions
from factors.result.registration import Registration, read_matrix
from factors.result.schema import number
from factors.result.validation import Validation
from factors.solve.gauss_newton import Termination
from factors.solve.noise import NoiseEstimate
from factors.solve.quality import Quality
from factors.terms.fit import ConditionsFit, LegTermsFit, TermTest
from factors.thresholds import CORRELATION_WARNING, OUTLIER_NORM_6D
from kinematics import __version__
from kinematics.conditions import ConditionTerms
from kinematics.errors import InputError
from kinematics.geometry import Geometry
from kinematics.leg_terms import DEFAULT_APPROACH, LegCorrection
from kinematics.parameters import ParameterLayout
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg

POSE_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(kw_only=True)
class CalibrationResult:
    """Everything :func:`factors.solve.pipeline.calibrate` found.

    Attributes:
        nominal, model: geometries before and after.
        layout: the parameter layout (42 or 48 parameters).
        theta: (n,) parameters, mm (``ds`` dimensionless).
        covariance: (n, n) mm^2 (NaN where unavailable).
        weights: (N, 6) per-component robust weights of the final solve.
        leg_residuals_mm: (N, 6) raw leg residuals at the solution.
        whitened_residuals: (N, 6) at the solution, unweighted.
        converged, iterations, final_error: of the final LM solve; variance_factor: a-posteriori sigma0^2 of the
            kept components (NaN without redundancy).
        identifiability: see :func:`factors.solve.identifiability.identifiability`.
        warnings: human-readable warnings.
        options: the options used.
        timings_s: wall time per stage.
        validation: accuracy on held-out samples, when computed.
        covariance_method: how the covariance was computed; stage_iterations: iterations per stage.
        registration: base_T_tracker and platform_T_target for tracker-frame data.
        software_version: of the subcal that computed it.
        calibrated_at: when the calibration ran, ISO 8601 UTC to the second ("" for Results of earlier versions).
        noise: the declared noise and the one the calibration used (learned from the data by default).
        quality: the quality gate's verdict (:mod:`factors.solve.quality`).
        poses: (N, 6) the measured poses in the base frame (mm, rad; tracker frame: mapped at the solution).
        conditions: reference, data range and tests of the condition terms, or None (docs/conditions.md).
        sessions: per combined session ``{index, n_samples, conditions?, base_T_tracker?}``, or None (one).
        terminations: how each iterating stage stopped (``huber_irls``, ``tukey_irls``,
            ``noise_rounds``, ``lm``; :class:`factors.solve.gauss_newton.Termination`); ``converged`` is ``lm``'s.
        accuracy: the accuracy claim and the adequacy checks behind it (:mod:`factors.accuracy.adequacy`), or None.
        term_selection: with ``terms: "auto"``, every candidate term set, the chosen one and why
            (:mod:`factors.terms.selection`), else None.
        leg_terms: the leg terms' tests and approach convention (``backlash``), or None.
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
    covariance_method: str = "inverse of the information of GTSAM's final linearisation (Cholesky)"
    stage_iterations: dict[str, int] = field(default_factory=dict)
    registration: Registration | None = None
    layout: ParameterLayout = field(default_factory=ParameterLayout)
    software_version: str = __version__
    calibrated_at: str = ""  # when the calibration ran: ISO 8601 UTC ("2026-12-18T20:15:03Z"); "" when unknown
    noise: NoiseEstimate | None = None
    quality: Quality | None = None
    poses: np.ndarray | None = None
    conditions: ConditionsFit | None = None
    sessions: list[dict[str, Any]] | None = None
    terminations: dict[str, Termination] = field(default_factory=dict)
    accuracy: Accuracy | None = None
    term_selection: dict[str, Any] | None = None
    leg_terms: LegTermsFit | None = None

    backlash_mm = property(
        lambda self: self.layout.blocks(self.theta)[:, self.layout.column("bk")] if self.layout.backlash else None,
        doc="(6,) the backlash term's k_i (mm, kinematics.backlash), or None without the term.",
    )

    def leg_correction(self, approach: str = DEFAULT_APPROACH, previous=None) -> LegCorrection | None:
        """The model's leg terms (:class:`kinematics.leg_terms.LegCorrection`) under ``approach``, or None."""
        return LegCorrection.of(self.layout, self.theta, approach, previous)

    @property
    def term_tests(self) -> tuple[TermTest, ...]:
        """The likelihood-ratio test of every term, condition terms then leg terms."""
        return (self.conditions.tests if self.conditions else ()) + (self.leg_terms.tests if self.leg_terms else ())

    @property
    def condition_terms(self) -> ConditionTerms | None:
        """The estimated condition terms (reference, gravity a_i b_i mm, thermal alpha_i 1/K), or None."""
        if self.conditions is None:
            return None
        blocks = self.layout.blocks(self.theta)
        gravity = thermal = statics = plates = None  # terms the tests dropped are absent: the model has none
        if self.layout.gravity:
            gravity = blocks[:, [self.layout.column("ga"), self.layout.column("gb")]]
        if self.layout.statics:
            statics = blocks[:, [self.layout.column(p) for p in ("sw", "sx", "sy", "sz")]]
        if self.layout.thermal:
            thermal = blocks[:, self.layout.column("ta")]
        if self.layout.plates:  # shared by the legs: leg 1's block holds it
            plates = blocks[0, [self.layout.column("tb"), self.layout.column("tp")]]
        return ConditionTerms(self.conditions.reference, gravity, thermal, self.conditions.data_range, statics, plates)

    @property
    def static_covariance(self) -> np.ndarray:
        """(42 or 48, 42 or 48) covariance of the static parameters (what the model geometry holds), mm^2."""
        idx = self.layout.static_indices()
        return self.covariance[np.ix_(idx, idx)]

    names = property(lambda self: self.layout.names, doc="Parameter names in order.")
    n_params = property(lambda self: self.layout.n_params, doc="Number of parameters.")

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
    def distances_mm(self) -> np.ndarray:
        """(N,) distance of each measured pose from home (mm; NaN when the poses are not known)."""
        if self.poses is None:
            return np.full(self.weights.shape[0], np.nan)
        return np.linalg.norm(self.poses[:, :3] - self.nominal.home_pose[:3], axis=1)

    def clean_leg_rms_mm(self) -> float:
        """RMS leg misfit (mm) over the samples with every pose component kept; NaN when there are none."""
        kept = self.weights.min(axis=1) > 0
        return float(np.sqrt(np.mean(self.leg_residuals_mm[kept] ** 2))) if kept.any() else float("nan")

    def predicted_command_errors(
        self, n_poses: int = 300, n_draws: int = 1000
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Command errors the covariance predicts over the workspace (42-parameter models only).

        Returns:
            ``(poses, position_mm, orientation_rad)``: (n_poses, 6) seeded Latin-hypercube poses
            (mm, rad) and the expected position (mm) and orientation (rad) error at each, shape
            (n_poses,); None for other layouts or a non-finite covariance.
        """
        covariance = self.static_covariance
        if self.layout.scale_factors or not np.all(np.isfinite(covariance)):
            return None
        from kinematics.bound import expected_validation_errors
        from kinematics.simulate import workspace_poses

        poses = workspace_poses(self.model, n_poses)
        position, orientation = expected_validation_errors(self.model, poses, covariance, n_draws=n_draws)
        return poses, position, orientation

    def predicted_squared_errors_at(
        self, poses: np.ndarray, conditions: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Expected squared command errors the covariance predicts at poses and conditions.

        Args:
            poses: (N, 6) targets (mm, rad).
            conditions: (N, 2) or (2,) [elevation deg, temperature C]; default the reference
                conditions (ignored by a model without condition terms).

        Returns:
            ((N,) E|position error|^2 mm^2, (N,) E|angle errors|^2 rad^2), from all parameters'
            covariance, the condition terms' included.
        """
        from kinematics.bound import condition_pose_sensitivity, expected_command_errors
        from kinematics.conditions import condition_features

        features = None
        if self.conditions is not None:
            c = self.condition_terms.broadcast(conditions, poses.shape[0])
            at = poses if self.layout.pose_dependent else None
            features = condition_features(c, self.conditions.reference, self.nominal, at)
        S = condition_pose_sensitivity(self.nominal, self.layout, self.theta, poses, features)
        return expected_command_errors(S, self.covariance)

    @property
    def usable(self) -> bool:
        """Whether the quality gate passed (True for results without a verdict)."""
        return self.quality is None or self.quality.usable

    @property
    def outliers(self) -> np.ndarray:
        """(N,) samples whose whitened 6-D norm exceeds the 99.9 % chi(6) quantile."""
        return np.linalg.norm(self.whitened_residuals, axis=1) > OUTLIER_NORM_6D

    def sample_reports(self) -> list[dict[str, Any]]:
        """Per-sample weight, outlier flag, residuals (the ``samples`` block)."""
        norms = np.linalg.norm(self.whitened_residuals, axis=1)
        outliers = self.outliers
        poses_deg = None if self.poses is None else poses_rad_to_deg(self.poses)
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
                    **({"pose": poses_deg[n].tolist()} if poses_deg is not None else {}),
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
            "termination": {stage: t.to_dict() for stage, t in self.terminations.items()},
            **({"registration": self.registration.to_dict()} if self.registration else {}),
            "final_error": self.final_error,
            "variance_factor": self.variance_factor,
            **({"noise": self.noise.to_dict()} if self.noise else {}),
            **({"quality": self.quality.to_dict()} if self.quality else {}),
            **({"accuracy": self.accuracy.to_dict()} if self.accuracy else {}),
            **({"term_selection": self.term_selection} if self.term_selection else {}),
            "samples": self.sample_reports(),
            "identifiability": self.identifiability,
            "validation": self.validation.to_dict() if self.validation else None,
            "warnings": self.warnings,
            "method": self.options.method,
            "options": self.options.to_dict(),
            "timings_s": self.timings_s,
            "software": {"name": "subcal", "version": self.software_version},
            "calibrated_at": self.calibrated_at or None,
        }
        if self.conditions is not None:
            doc["conditions"] = {**self.conditions.to_dict(), "estimates": self.condition_terms.to_dict()}
        if self.leg_terms is not None:
            correction = self.leg_correction()  # None when the tests dropped every leg term
            doc["leg_terms"] = {**self.leg_terms.to_dict(), "estimates": correction.estimates() if correction else {}}
        if self.sessions is not None:
            doc["sessions"] = self.sessions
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
        leg_terms = _part(doc, "leg_terms", LegTermsFit.from_dict, f"{prefix}leg_terms")
        layout = layout if leg_terms is None else leg_terms.layout_of(layout)
        n = layout.n_params
        covariance = read_matrix(doc, "covariance", where or "result", n)
        samples = doc.get("samples") or []
        weights, residuals, whitened = _sample_arrays(samples, f"{prefix}samples")
        options_doc = dict(doc.get("options") or {})
        options = CalibrationOptions.from_dict(options_doc, f"{prefix}options")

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
            final_error=number(doc.get("final_error")),
            variance_factor=number(doc.get("variance_factor")),
            identifiability=dict(doc.get("identifiability") or {}),
            warnings=list(doc.get("warnings") or []),
            options=options,
            timings_s=dict(doc.get("timings_s") or {}),
            validation=_part(doc, "validation", Validation.from_dict, f"{prefix}validation"),
            covariance_method=str(doc.get("covariance_method", "")),
            stage_iterations=dict(doc.get("stage_iterations") or {}),
            registration=_part(doc, "registration", Registration.from_dict, f"{prefix}registration"),
            layout=layout,
            software_version=str((doc.get("software") or {}).get("version", "")),
            calibrated_at=str(doc.get("calibrated_at") or ""),  # absent in Results of earlier versions
            noise=_part(doc, "noise", NoiseEstimate.from_dict, f"{prefix}noise"),
            quality=_part(doc, "quality", Quality.from_dict, f"{prefix}quality"),
            poses=_sample_poses(samples),
            conditions=_part(doc, "conditions", ConditionsFit.from_dict, f"{prefix}conditions"),
            sessions=doc.get("sessions"),
            terminations=_terminations(doc.get("termination"), f"{prefix}termination"),
            accuracy=_part(doc, "accuracy", Accuracy.from_dict, f"{prefix}accuracy"),
            term_selection=doc.get("term_selection"),
            leg_terms=leg_terms,
        )


def _part(doc: dict, key: str, parse, where: str):
    """``parse(doc[key], where)``, or None where the part is null or absent."""
    return None if doc.get(key) is None else parse(doc[key], where)


def _terminations(doc: Any, where: str) -> dict[str, Termination]:
    """The ``termination`` block (absent in documents of earlier versions: empty)."""
    if doc is None:
        return {}
    try:
        return {str(stage): Termination.from_dict(t) for stage, t in doc.items()}
    except (KeyError, TypeError, ValueError, AttributeError):
        raise InputError(where, "expected {stage: {status, message, ...}}") from None


def _sample_arrays(samples: list, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample component weights, leg residuals (mm) and whitened residuals, each (N, 6)."""
    try:
        weights = np.array([s["component_weights"] for s in samples], dtype=float).reshape(-1, 6)
        residuals = np.array([s["residual_mm"] for s in samples], dtype=float).reshape(-1, 6)
        whitened = np.array([s.get("whitened_residual", [np.nan] * 6) for s in samples], dtype=float).reshape(-1, 6)
    except (KeyError, TypeError, ValueError):
        raise InputError(where, "expected per-sample component_weights and residual_mm") from None
    return weights, residuals, whitened


def _sample_poses(samples: list) -> np.ndarray | None:
    """(N, 6) poses (mm, rad) of the samples' ``pose`` fields, or None when the document has none."""
    if not samples or "pose" not in samples[0]:
        return None
    try:
        return poses_deg_to_rad(np.array([s["pose"] for s in samples], dtype=float))
    except (KeyError, TypeError, ValueError):
        raise InputError("samples", "expected a 6-number pose per sample") from None
