"""Calibrate the 42 parameters of a Session: robust estimation on the factor graph.

Methods (``CalibrationOptions.method``):

* ``"robust"`` (default): per-component M-estimation. The whitened residual of
  a sample is the measured-pose error over its sigmas, component by component
  (:mod:`kinematics.leg_noise`), so a corrupted pose component (the paper's
  impulses) can be down-weighted alone. Weights come from IRLS on the
  vectorised linearisation of the graph's factors, relinearised until the
  estimate settles: Huber (k = 1.345) from the nominal, then Tukey's biweight
  (c = 3.5, see :mod:`factors.robust`) from the Huber solution. Components beyond c are then rejected,
  the rest kept at weight 1, and GTSAM's Levenberg-Marquardt solves the factor
  graph with those weights; ``gtsam.Marginals`` gives the covariance, which is
  then the exact least-squares covariance of the kept components.
* ``"huber"``: the SPEC's single-stage design and the paper's loss: GTSAM's
  Huber m-estimator on each 6-D factor, threshold on the whitened norm
  (default ``sqrt(chi2.ppf(0.95, 6)) = 3.55``), solved by GTSAM LM directly.
* ``"least-squares"``: the same graph without a robust loss.

Non-convergence, rank deficiency and implausible residuals are reported in the
result (``converged``, ``warnings``), never hidden; impossible input raises
:class:`kinematics.errors.InputError`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import gtsam
import numpy as np

from factors.graph import CalibrationGraph
from factors.identifiability import WEAK_TOL, describe_direction, identifiability
from factors.leg_factor import LEG_KEYS
from factors.robust import HUBER_6D_K, HUBER_K, OUTLIER_NORM_6D, TUKEY_C, huber_weights, tukey_weights
from kinematics.errors import InputError
from kinematics.geometry import N_LEGS, Geometry, parameter_names
from kinematics.session import Session

METHODS = ("robust", "huber", "least-squares")
MIN_SAMPLES = 7  # 6 equations per sample, 42 unknowns
POSE_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
# Leg residuals at the nominal this large cannot come from parameter errors of a
# few mm: the poses or legs are in the wrong unit or frame.
IMPLAUSIBLE_RESIDUAL_MM = 20.0
CORRELATION_WARNING = 0.9


@dataclass
class CalibrationOptions:
    """Options of :func:`calibrate`.

    Attributes:
        method: ``"robust"``, ``"huber"`` or ``"least-squares"``.
        prior_sigma_mm: 1-sigma of the zero-mean priors on all 42 parameters,
            mm; None switches the priors off (then the pose set must identify
            every parameter).
        huber_k: Huber threshold in whitened units; default 1.345 per
            component (robust) or 3.55 on the 6-D norm (huber).
        tukey_c: Tukey threshold (robust); components beyond it are rejected.
        max_iterations: LM iterations at most.
        relative_error_tol, absolute_error_tol: LM stopping tolerances.
        lambda_initial: LM initial damping.
        irls_max_iterations: IRLS iterations per linearisation (robust).
        scale_factors: also estimate a length-scale error ``ds{i}`` per leg
            (the 48-parameter model, for screw-pitch or spool errors).
        scale_prior_sigma: 1-sigma of the zero-mean priors on ``ds{i}`` (dimensionless).
    """

    method: str = "robust"
    prior_sigma_mm: float | None = 10.0
    huber_k: float | None = None
    tukey_c: float = TUKEY_C
    max_iterations: int = 100
    relative_error_tol: float = 1e-10
    absolute_error_tol: float = 1e-12
    lambda_initial: float = 1e-5
    irls_max_iterations: int = 100
    scale_factors: bool = False
    scale_prior_sigma: float = 1e-3

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError("options.method", f"unknown method {self.method!r}; known {list(METHODS)}")
        if self.prior_sigma_mm is not None and not (np.isfinite(self.prior_sigma_mm) and self.prior_sigma_mm > 0):
            raise InputError(
                "options.prior_sigma_mm", f"must be a positive number of mm or null, got {self.prior_sigma_mm}"
            )
        if self.huber_k is not None and not (np.isfinite(self.huber_k) and self.huber_k > 0):
            raise InputError("options.huber_k", f"must be positive (whitened units), got {self.huber_k}")
        if not (np.isfinite(self.tukey_c) and self.tukey_c > 0):
            raise InputError("options.tukey_c", f"must be positive (whitened units), got {self.tukey_c}")
        if not (1e-9 <= self.scale_prior_sigma <= 0.1):
            raise InputError("options.scale_prior_sigma", f"must be in [1e-9, 0.1], got {self.scale_prior_sigma}")
        for name in ("max_iterations", "irls_max_iterations"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"options.{name}", "must be at least 1")

    @property
    def effective_huber_k(self) -> float:
        """The Huber threshold in use (whitened units)."""
        if self.huber_k is not None:
            return self.huber_k
        return HUBER_6D_K if self.method == "huber" else HUBER_K

    @classmethod
    def from_dict(cls, doc: dict[str, Any] | None) -> CalibrationOptions:
        """Parse an options object; unknown fields are rejected."""
        doc = doc or {}
        if not isinstance(doc, dict):
            raise InputError("options", "expected an object")
        allowed = set(cls.__dataclass_fields__)
        extra = set(doc) - allowed
        if extra:
            raise InputError("options", f"unknown fields {sorted(extra)}; allowed {sorted(allowed)}")
        return cls(**doc)


@dataclass
class CalibrationResult:
    """Everything :func:`calibrate` found. ``to_dict`` gives the SPEC Result document.

    Attributes:
        nominal, model: geometries before and after.
        theta: (n,) parameters (n = 42, or 48 with the scale errors), mm (ds dimensionless).
        covariance: (n, n) mm^2.
        weights: (N, 6) per-component robust weights of the final solve.
        leg_residuals_mm: (N, 6) at the solution.
        whitened_residuals: (N, 6) at the solution, unweighted.
        converged, iterations, final_error: of the final LM solve.
        variance_factor: a-posteriori sigma0^2 of the kept components.
        identifiability: see :func:`factors.identifiability.identifiability`.
        warnings: human-readable warnings.
        options: the options used.
        timings_s: wall time per stage.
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
    validation: dict[str, Any] | None = None
    covariance_method: str = "gtsam.Marginals"
    stage_iterations: dict[str, int] = field(default_factory=dict)
    registration: dict[str, Any] | None = None

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in order (42 or 48)."""
        return parameter_names(self.theta.size)

    @property
    def std(self) -> np.ndarray:
        """(n,) 1-sigma parameter uncertainties, mm."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        """(n, n) correlation matrix."""
        s = self.std
        return self.covariance / np.outer(s, s)

    def correlation_warnings(self, threshold: float = CORRELATION_WARNING) -> list[dict[str, Any]]:
        """Parameter pairs with |r| above ``threshold``."""
        r = self.correlation
        i, j = np.nonzero(np.triu(np.abs(r) > threshold, k=1))
        return [
            {"a": self.names[a], "b": self.names[b], "r": round(float(r[a, b]), 4)} for a, b in zip(i, j, strict=True)
        ]

    def sample_reports(self) -> list[dict[str, Any]]:
        """Per-sample weight, outlier flag, residuals (SPEC ``samples``)."""
        norms = np.linalg.norm(self.whitened_residuals, axis=1)
        out = []
        for n in range(self.weights.shape[0]):
            rejected = [POSE_COMPONENTS[k] for k in range(6) if self.weights[n, k] == 0.0]
            out.append(
                {
                    "index": n,
                    "weight": float(np.mean(self.weights[n])),
                    "outlier": bool(norms[n] > OUTLIER_NORM_6D),
                    "residual_mm": self.leg_residuals_mm[n].tolist(),
                    "whitened_norm": float(norms[n]),
                    "component_weights": self.weights[n].tolist(),
                    "rejected_components": rejected,
                }
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        """The SPEC section 2 Calibration result document (mm, deg)."""
        from kinematics import __version__

        return {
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
            **({"registration": self.registration} if self.registration else {}),
            "final_error": self.final_error,
            "variance_factor": self.variance_factor,
            "samples": self.sample_reports(),
            "identifiability": self.identifiability,
            "validation": self.validation,
            "warnings": self.warnings,
            "method": self.options.method,
            "options": {**asdict(self.options), "huber_k": self.options.effective_huber_k},
            "timings_s": self.timings_s,
            "software": {"name": "subcal", "version": __version__},
        }


def _median_nominal_residual(geometry: Geometry, lengths: np.ndarray, poses: np.ndarray) -> float:
    """Median |leg residual| (mm) of the nominal model at the measured poses."""
    from kinematics.inverse import leg_lengths

    return float(np.median(np.abs(lengths - leg_lengths(geometry, poses))))


# Plausible ranges, relative to the nominal at home: a leg changes by far less
# than half its length over any real stroke, and the platform stays within
# half a leg length and 45 deg of home.
LEG_RANGE = (0.5, 1.5)
MAX_ANGLE_DEG = 45.0


def _home_lengths(session: Session) -> np.ndarray:
    from kinematics.inverse import leg_lengths

    return leg_lengths(session.geometry, session.geometry.home_pose)


def _check_leg_range(session: Session) -> None:
    home = _home_lengths(session)
    low, high = LEG_RANGE[0] * home.min(), LEG_RANGE[1] * home.max()
    bad = np.flatnonzero(np.any((session.leg_lengths < low) | (session.leg_lengths > high), axis=1))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"samples[{k}].leg_lengths",
            f"{session.leg_lengths[k].round(3).tolist()} mm is outside the plausible range "
            f"[{low:.1f}, {high:.1f}] mm of this actuator ({bad.size} samples)",
        )


def _check_pose_range(session: Session) -> None:
    home = _home_lengths(session)
    offset = np.linalg.norm(session.poses[:, :3] - session.geometry.home_pose[:3], axis=1)
    angles = np.rad2deg(np.abs(session.poses[:, 3:])).max(axis=1)
    bad = np.flatnonzero((offset > 0.5 * home.mean()) | (angles > MAX_ANGLE_DEG))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"samples[{k}].pose",
            f"is {offset[k]:.1f} mm and {angles[k]:.1f} deg from home, far outside any workspace of this "
            f"actuator ({bad.size} samples); poses are [x, y, z] in mm (absolute, z near the home height "
            f"{session.geometry.home_height:g} mm) and angles in deg",
        )


def _check_input(session: Session, options: CalibrationOptions, cal: CalibrationGraph) -> list[str]:
    warnings: list[str] = []
    n = session.n_samples
    if n < MIN_SAMPLES:
        raise InputError(
            "samples",
            f"{n} samples cannot determine 42 parameters: at least {MIN_SAMPLES} are needed "
            "(6 leg equations each); 50 well-spread poses are recommended",
        )
    _check_leg_range(session)
    median = _median_nominal_residual(session.geometry, session.leg_lengths, session.poses)
    # A unit mistake fits the nominal far worse than the same data read in the
    # likely intended unit: test the two common ones explicitly.
    for label, scale in (
        ("angles look like radians where degrees are expected", np.r_[1, 1, 1, 180 / np.pi * np.ones(3)]),
        ("positions look like metres where millimetres are expected", np.r_[1e3, 1e3, 1e3, 1, 1, 1]),
    ):
        alternative = _median_nominal_residual(session.geometry, session.leg_lengths, session.poses * scale)
        if median > 1.0 and alternative < 0.2 * median:
            raise InputError(
                "samples",
                f"{label}: read as given, legs and poses disagree with the nominal model by a median of "
                f"{median:.2f} mm, but by {alternative:.2f} mm after conversion. Send mm and deg.",
            )
    _check_pose_range(session)
    if median > IMPLAUSIBLE_RESIDUAL_MM:
        raise InputError(
            "samples",
            f"leg lengths and poses disagree with the nominal model by a median of {median:.1f} mm, far beyond "
            "parameter errors of a few mm and the declared noise: check units (mm, deg), the leg-length zero "
            "and the frame of the poses.",
        )
    angle_span_deg = float(np.rad2deg(np.ptp(session.poses[:, 3:], axis=0)).max())
    position_span_mm = float(np.ptp(session.poses[:, :3], axis=0).max())
    if angle_span_deg < 0.1 and position_span_mm > 1.0:
        warnings.append(
            f"the angles span only {angle_span_deg:.3g} deg while the positions span {position_span_mm:.3g} mm: "
            "if the angles were given in radians, convert them to degrees"
        )
    _, unique_counts = np.unique(np.round(session.poses, 9), axis=0, return_counts=True)
    if unique_counts.size == 1:
        warnings.append("all samples are at one pose: most parameter combinations are unidentifiable")
    elif np.any(unique_counts > 1):
        warnings.append(f"{int(np.sum(unique_counts[unique_counts > 1] - 1))} duplicate poses in the session")
    return warnings


def _irls(
    cal: CalibrationGraph,
    theta: np.ndarray,
    weight_fn,
    options: CalibrationOptions,
    max_relinearizations: int = 8,
    tol_mm: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, int]:
    """IRLS on successive linearisations, to ``tol_mm`` in the parameters.

    ``weight_fn`` maps (M,) whitened residuals to weights; a fixed-weight
    function makes this plain Gauss-Newton. Returns (theta, final weights
    (N, 6), inner iterations).
    """
    P = cal.prior_information
    total = 0
    for _ in range(max_relinearizations):
        e0, J = cal.linearize(theta)
        A = J.reshape(-1, cal.n_params)
        b = e0.reshape(-1)
        d = np.zeros(cal.n_params)
        w = weight_fn(b)
        for _ in range(options.irls_max_iterations):
            sw = np.sqrt(w)
            Aw = A * sw[:, None]
            H = Aw.T @ Aw + P
            g = Aw.T @ (sw * b) + P @ theta
            d_new = -np.linalg.solve(H, g)
            total += 1
            change = np.max(np.abs(d_new - d))
            d = d_new
            w = weight_fn(b + A @ d)
            if change < tol_mm:
                break
        theta = theta + d
        if np.max(np.abs(d)) < tol_mm:
            break
    e, _ = cal.linearize(theta, want_jacobian=False)
    return theta, weight_fn(e), total


def _joint_covariance(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[np.ndarray, str]:
    """(42, 42) covariance of the graph's variables at ``values``, and how it was computed.

    ``gtsam.Marginals`` (Cholesky). Should it still find the system
    indeterminate (preconditioning makes that rare), the same linearised graph
    is inverted through the SVD of its whitened Jacobian, whose condition
    number is the square root of the information's.
    """
    keys = gtsam.KeyVector(list(LEG_KEYS))
    try:
        return gtsam.Marginals(graph, values).jointMarginalCovariance(keys).fullMatrix(), "gtsam.Marginals"
    except RuntimeError:
        pass
    ordering = gtsam.Ordering()
    for key in LEG_KEYS:
        ordering.push_back(key)
    A, _ = graph.linearize(values).jacobian(ordering)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    if s[-1] <= s[0] * 1e-14:
        return np.full((A.shape[1], A.shape[1]), np.nan), "unavailable (singular information)"
    return (Vt.T / s**2) @ Vt, "svd of the linearised graph (Marginals: ill-conditioned)"


def lm_params(options: CalibrationOptions) -> gtsam.LevenbergMarquardtParams:
    """GTSAM LM parameters from the options (iterations, tolerances, initial damping)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(options.max_iterations))
    params.setRelativeErrorTol(options.relative_error_tol)
    params.setAbsoluteErrorTol(options.absolute_error_tol)
    params.setlambdaInitial(options.lambda_initial)
    return params


def calibrate(session: Session, options: CalibrationOptions | None = None) -> CalibrationResult:
    """Estimate the 42 parameters of ``session`` and their covariance.

    Minimises ``sum_n rho(M_n r_n(theta)) + |theta|^2 / (2 prior_sigma^2)`` where
    ``r_n`` (6,) are the leg-length residuals of sample n (mm), whitened by the
    measured-pose noise propagated into leg space (:mod:`kinematics.leg_noise`)
    and ``rho`` the method's loss (see the module docstring).

    Args:
        session: N samples with nominal geometry and noise.
        options: method and solver options (defaults: robust, 10 mm priors).

    Returns:
        A :class:`CalibrationResult`; ``converged`` False and ``warnings`` when
        LM did not converge or the pose set does not identify the parameters.

    Raises:
        InputError: too few samples, or legs and poses inconsistent far beyond
            the noise (unit or frame mistakes); rank deficiency with priors off.
    """
    options = options or CalibrationOptions()
    if session.frame == "tracker":
        from factors.registration import calibrate_tracker

        return calibrate_tracker(session, options)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    noise_model = None
    if options.method == "huber":
        noise_model = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(options.effective_huber_k),
            gtsam.noiseModel.Unit.Create(N_LEGS),
        )
    cal = CalibrationGraph(
        session, options.prior_sigma_mm, noise_model, options.scale_factors, options.scale_prior_sigma
    )
    n_params = cal.n_params
    warnings = _check_input(session, options, cal)
    timings["build"] = time.perf_counter() - t0

    # Without priors the data alone must identify every parameter: check before solving.
    if options.prior_sigma_mm is None:
        _, J0 = cal.linearize(np.zeros(n_params))
        ident0 = identifiability(J0.reshape(-1, n_params))
    if options.prior_sigma_mm is None and ident0["rank"] < n_params:
        raise InputError(
            "samples",
            f"the pose set identifies only {ident0['rank']} of {n_params} parameter combinations and priors are off "
            "(prior_sigma_mm = null): add well-spread poses or enable the priors",
        )

    theta = np.zeros(n_params)
    weights = np.ones((session.n_samples, N_LEGS))
    stages: dict[str, int] = {}
    t1 = time.perf_counter()
    if options.method == "robust":
        k = options.effective_huber_k
        theta, _, stages["huber_irls"] = _irls(cal, theta, lambda e: huber_weights(e, k), options)
        theta, _, stages["tukey_irls"] = _irls(cal, theta, lambda e: tukey_weights(e, options.tukey_c), options)
        e, _ = cal.linearize(theta, want_jacobian=False)
        weights = (np.abs(e) <= options.tukey_c).astype(float)
        cal.set_weights(weights)
        # Gauss-Newton on the kept components, so that LM starts at (or next to) the optimum
        kept = weights.reshape(-1)
        theta, _, stages["gauss_newton"] = _irls(cal, theta, lambda e: kept, options, tol_mm=1e-9)
    timings["robust_weights"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    converged, iterations, values = True, 0, cal.values_from_theta(theta)
    for _ in range(3):  # rerun only if the kept set changes at the LM solution
        optimizer = gtsam.LevenbergMarquardtOptimizer(cal.graph, values, lm_params(options))
        values = optimizer.optimize()
        iterations += optimizer.iterations()
        converged = optimizer.iterations() < options.max_iterations
        theta = cal.theta_from_values(values)
        if options.method != "robust":
            break
        e, _ = cal.linearize(theta, want_jacobian=False)
        new_weights = (np.abs(e) <= options.tukey_c).astype(float)
        if np.array_equal(new_weights, weights):
            break
        weights = new_weights
        cal.set_weights(weights)
    final_error = float(optimizer.error())
    if not np.all(np.isfinite(theta)) or not np.isfinite(final_error):
        converged = False
        warnings.append("LM produced non-finite values: the result is not usable")
    elif not converged:
        warnings.append(f"LM did not converge within {options.max_iterations} iterations")
    timings["lm"] = time.perf_counter() - t2
    stages["lm"] = iterations

    e, J = cal.linearize(theta)
    if options.method == "huber":
        weights = np.repeat(
            huber_weights(np.linalg.norm(e, axis=1), options.effective_huber_k)[:, None], N_LEGS, axis=1
        )
    sw = np.sqrt(weights)
    ident = identifiability((J * sw[:, :, None]).reshape(-1, n_params))

    t3 = time.perf_counter()
    if ident["rank"] < n_params:
        if options.prior_sigma_mm is None:
            raise InputError(
                "samples", f"the kept samples identify only {ident['rank']} of {n_params} parameter combinations"
            )
        weakest = "; ".join(describe_direction(d) for d in ident["weak_directions"][:2])
        warnings.append(
            f"the pose set identifies only {ident['rank']} of {n_params} parameter combinations; the other "
            f"{n_params - ident['rank']} are set by the priors alone, and so is their covariance "
            f"(weakest: {weakest})"
        )
    elif ident["singular_values"][-1] < WEAK_TOL:
        warnings.append(
            "weakly identified parameter combination (relative singular value "
            f"{ident['singular_values'][-1]:.1e}): {describe_direction(ident['weak_directions'][0])}"
        )
    covariance_phi, covariance_method = _joint_covariance(cal.graph, values)
    covariance = cal.covariance_of_theta(covariance_phi)
    if not np.all(np.isfinite(covariance)):
        warnings.append("covariance unavailable: the information matrix is singular")
    timings["covariance"] = time.perf_counter() - t3

    kept = weights > 0
    dof = int(kept.sum()) - n_params
    variance_factor = float(np.sum((e[kept]) ** 2) / dof) if dof > 0 else float("nan")
    if np.isfinite(variance_factor) and variance_factor > 25.0:
        warnings.append(
            f"residuals are {np.sqrt(variance_factor):.1f} times the declared noise: the noise sigmas are too "
            "small, the data contain outliers (method 'robust' rejects them), or errors the model lacks "
            "(units, frame, compliance)"
        )
    rejected = int((~kept).sum())
    if rejected > 0.25 * kept.size:
        warnings.append(f"{rejected} of {kept.size} pose components were rejected as outliers")

    timings["total"] = time.perf_counter() - t0
    return CalibrationResult(
        nominal=session.geometry,
        model=session.geometry.with_parameters(theta),
        theta=theta,
        covariance=covariance,
        weights=weights,
        leg_residuals_mm=cal.leg_residuals(theta),
        whitened_residuals=e,
        converged=bool(converged),
        iterations=int(iterations),
        final_error=final_error,
        variance_factor=variance_factor,
        identifiability=ident,
        warnings=warnings,
        options=options,
        timings_s=timings,
        covariance_method=covariance_method,
        stage_iterations=stages,
    )
