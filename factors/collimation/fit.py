"""Fitting a collimation model: robust per axis, bad rows set aside whole, terms chosen by blocked cross-validation.

1. Per axis, Huber then Tukey iteratively reweighted least squares with a scale learned from the data (MAD of the
   Huber residuals), as the calibrator's robust stages do.
2. A wavefront solution that went wrong spoils several axes at once: a row's squared standardised residuals are
   summed over its axes and the row set aside whole beyond the chi-square quantile
   (:data:`factors.thresholds.COLLIMATION_OUTLIER_SURVIVAL`); then plain least squares on the kept rows, again
   until the kept set stands. Coefficients, covariance ``s^2 (X^T X)^-1`` and scale come from that last fit.
3. Cross-validation in contiguous blocks of time order (a drift is not hidden by interleaving): the held-out
   scale, the CV chi-square, and with ``terms="auto"`` the term set per axis (the smallest within one standard
   error of the best).
4. Adequacy: the lag-1 autocorrelation of the time-ordered residuals and the CV chi-square, per axis.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.special import chdtrc, chdtri, ndtr

from factors.collimation.data import CollimationData
from factors.collimation.model import (
    BASE_TERMS,
    CONFOUNDED_WARNING,
    DAY_S,
    DEFAULT_TERMS,
    AxisFit,
    CollimationModel,
    basis,
)
from factors.collimation.schema import TERMS
from factors.solve.robust import huber_weights, tukey_weights
from factors.thresholds import (
    COLLIMATION_ADEQUACY_P,
    COLLIMATION_FOLDS,
    COLLIMATION_MIN_ELEVATION_SPAN_DEG,
    COLLIMATION_MIN_EXTRA_ROWS,
    COLLIMATION_MIN_TEMPERATURE_SPAN_C,
    COLLIMATION_OUTLIER_SURVIVAL,
    CONFOUNDING_R,
    DIVISION_FLOOR,
    MAD_TO_SIGMA,
    ROUNDING,
)
from kinematics.errors import InputError

OPTIONAL_TERMS = ("T", "sin_2el", "cos_2el", "time")  # what --terms auto adds to BASE_TERMS
IRLS_ROUNDS = 30
MAX_OUTLIER_SHARE = 0.25  # more rows set aside than this: the data, not a few solutions, went wrong
MAX_KEPT_ROUNDS = 10


def fit_collimation(data: CollimationData, terms: tuple[str, ...] | str = DEFAULT_TERMS) -> CollimationModel:
    """The collimation model of ``data`` with ``terms`` (a tuple of :data:`factors.collimation.schema.TERMS`, the
    same for every axis) or ``"auto"`` (per axis by cross-validation from ``1, sin_el, cos_el`` plus any of
    ``T, sin_2el, cos_2el, time`` the data can support).

    Raises:
        InputError: naming ``terms`` or the data's field: unknown terms, a constant elevation or temperature for a
            term that needs it, a time term without times, fewer rows than terms + 3.
    """
    auto = terms == "auto"
    widest = _candidate_pool(data) if auto else _checked_terms(data, tuple(terms))
    days = None if data.time_s is None else (data.time_s - data.time_s.min()) / DAY_S
    X_all = basis(widest, data.elevation_deg, data.temperature_c, days)
    Y = np.column_stack(list(data.values.values()))
    kept, threshold = _kept_rows(X_all, Y)
    order = data.order()
    fits, warnings = {}, []
    r = _temperature_time_r(data, kept)
    confounded = r is not None and abs(r) > CONFOUNDING_R

    def design(terms: tuple[str, ...]) -> np.ndarray:
        return basis(terms, data.elevation_deg, data.temperature_c, days)

    for j, axis in enumerate(data.axes):
        chosen, candidates = _choose(widest, X_all, Y[:, j], kept, order) if auto else (widest, None)
        fits[axis] = _axis_fit(design, chosen, Y[:, j], kept, order, candidates, confounded and days is not None)
    if confounded:
        warnings.append(CONFOUNDED_WARNING.format(r=r))
    outliers = np.flatnonzero(~kept).tolist()
    if len(outliers) > data.n_rows * MAX_OUTLIER_SHARE:
        warnings.append(f"{len(outliers)} of {data.n_rows} rows set aside as bad solutions: check the data")
    reasons = [reason for axis, fit in fits.items() for reason in _adequacy_reasons(axis, fit, len(fits))]
    origin = None if data.time_s is None else float(data.time_s.min())
    return CollimationModel(
        axes=fits,
        n_rows=data.n_rows,
        outliers=outliers,
        ranges=_ranges(data, kept, days),
        time_origin_s=origin,
        temperature_time_r=r,
        confounded=confounded,
        model_adequate=not reasons,
        reasons=reasons,
        warnings=warnings,
        outlier_threshold=threshold,
    )


def _checked_terms(data: CollimationData, terms: tuple[str, ...]) -> tuple[str, ...]:
    unknown = [t for t in terms if t not in TERMS]
    if unknown or not terms:
        raise InputError("terms", f"unknown terms {unknown}; known {list(TERMS)} (or auto)")
    if len(set(terms)) != len(terms):
        raise InputError("terms", f"each term at most once, got {list(terms)}")
    if "time" in terms and data.time_s is None:
        raise InputError("terms", "the time term (a drift) needs a time in every row")
    span = np.ptp(data.elevation_deg)
    if span < COLLIMATION_MIN_ELEVATION_SPAN_DEG and any(
        t in terms for t in ("sin_el", "cos_el", "sin_2el", "cos_2el")
    ):
        raise InputError(
            "rows.elevation_deg",
            f"spans {span:.3g} deg: at least {COLLIMATION_MIN_ELEVATION_SPAN_DEG:g} deg are needed to tell sin(el), "
            "cos(el) and the constant apart; measure at more elevations",
        )
    if "T" in terms and np.ptp(data.temperature_c) < COLLIMATION_MIN_TEMPERATURE_SPAN_C:
        raise InputError(
            "terms",
            f"the temperature spans {np.ptp(data.temperature_c):.3g} C: the T term needs at least "
            f"{COLLIMATION_MIN_TEMPERATURE_SPAN_C:g} C (drop it, or measure on other days)",
        )
    needed = len(terms) + COLLIMATION_MIN_EXTRA_ROWS
    if data.n_rows < needed:
        raise InputError("rows", f"{data.n_rows} rows for {len(terms)} terms: at least {needed} are needed")
    return terms


def _candidate_pool(data: CollimationData) -> tuple[str, ...]:
    """The widest term set auto may use: the base and whatever optional terms the data can support."""
    pool = list(BASE_TERMS)
    if np.ptp(data.temperature_c) >= COLLIMATION_MIN_TEMPERATURE_SPAN_C:
        pool.append("T")
    pool += ["sin_2el", "cos_2el"]
    if data.time_s is not None:
        pool.append("time")
    while len(pool) > len(BASE_TERMS) and data.n_rows < 2 * (len(pool) + COLLIMATION_MIN_EXTRA_ROWS):
        pool.pop()  # few rows: fewer candidates (the last, least physical first)
    return _checked_terms(data, tuple(pool))


def _irls(X: np.ndarray, y: np.ndarray, weight_of, scale: float | None) -> tuple[np.ndarray, float]:
    """Iteratively reweighted least squares with ``weight_of(u)`` of standardised residuals; (beta, scale)."""
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    for _ in range(IRLS_ROUNDS):
        r = y - X @ beta
        s = (
            scale
            if scale is not None
            else max(MAD_TO_SIGMA * float(np.median(np.abs(r - np.median(r)))), DIVISION_FLOOR)
        )
        w = weight_of(r / s)
        sw = np.sqrt(w)
        new = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
        done = np.allclose(new, beta, rtol=ROUNDING, atol=DIVISION_FLOOR)
        beta = new
        if done:
            break
    return beta, s


def _kept_rows(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, float]:
    """Rows kept (N,) bool and the row statistic's threshold: robust start, then least squares on the kept rows
    until the kept set stands."""
    n_axes = Y.shape[1]
    threshold = float(chdtri(n_axes, COLLIMATION_OUTLIER_SURVIVAL))
    U = np.empty_like(Y)
    for j in range(n_axes):
        beta, s = _irls(X, Y[:, j], huber_weights, None)
        beta, _ = _irls(X, Y[:, j], tukey_weights, s)
        r = Y[:, j] - X @ beta
        U[:, j] = r / max(MAD_TO_SIGMA * float(np.median(np.abs(r))), DIVISION_FLOOR)
    kept = (U**2).sum(axis=1) <= threshold
    for _ in range(MAX_KEPT_ROUNDS):
        if kept.sum() < X.shape[1] + COLLIMATION_MIN_EXTRA_ROWS:
            raise InputError("rows", f"only {int(kept.sum())} rows agree with each other: too few to fit the terms")
        for j in range(n_axes):
            beta = np.linalg.lstsq(X[kept], Y[kept, j], rcond=None)[0]
            r = Y[:, j] - X @ beta
            s = np.sqrt(np.sum(r[kept] ** 2) / (kept.sum() - X.shape[1]))
            U[:, j] = r / max(s, DIVISION_FLOOR)
        new = (U**2).sum(axis=1) <= threshold
        if np.array_equal(new, kept):
            break
        kept = new
    return kept, threshold


def _folds(order: np.ndarray, kept: np.ndarray) -> list[np.ndarray]:
    """Contiguous blocks of the kept rows in time order (row indices)."""
    rows = order[kept[order]]
    return [b for b in np.array_split(rows, min(COLLIMATION_FOLDS, max(2, rows.size // 4))) if b.size]


def _cross_validation(
    X: np.ndarray, y: np.ndarray, kept: np.ndarray, order: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Held-out errors (n_kept,) in time order and their variance factors ``1 + x (X^T X)^-1 x^T`` (n_kept,)."""
    errors, factors = [], []
    for block in _folds(order, kept):
        train = kept.copy()
        train[block] = False
        XtX_inv = np.linalg.pinv(X[train].T @ X[train])
        beta = XtX_inv @ X[train].T @ y[train]
        errors.append(y[block] - X[block] @ beta)
        factors.append(1.0 + np.einsum("mp,pq,mq->m", X[block], XtX_inv, X[block]))
    return np.concatenate(errors), np.concatenate(factors)


def _choose(widest, X_all, y, kept, order) -> tuple[tuple[str, ...], list[dict]]:
    """The term set of one axis by blocked cross-validation: the smallest within one standard error of the best."""
    optional = [t for t in widest if t not in BASE_TERMS]
    rows = []
    for k in range(len(optional) + 1):
        for extra in itertools.combinations(optional, k):
            terms = tuple(t for t in widest if t in BASE_TERMS or t in extra)
            columns = [widest.index(t) for t in terms]
            e, _ = _cross_validation(X_all[:, columns], y, kept, order)
            rows.append({"terms": list(terms), "cv_rms": float(np.sqrt(np.mean(e**2))), "_sq": e**2})
    best = min(rows, key=lambda c: c["cv_rms"])
    bound = np.mean(best["_sq"]) + np.std(best["_sq"]) / np.sqrt(best["_sq"].size)
    chosen = min((c for c in rows if np.mean(c["_sq"]) <= bound), key=lambda c: (len(c["terms"]), c["cv_rms"]))
    table = [{"terms": c["terms"], "cv_rms": c["cv_rms"], "chosen": c is chosen} for c in rows]
    return tuple(chosen["terms"]), table


def _ls(X, y):
    XtX_inv = np.linalg.pinv(X.T @ X)
    beta = XtX_inv @ X.T @ y
    r = y - X @ beta
    return beta, r, XtX_inv


def _axis_fit(design, terms, y, kept, order, candidates, confounded) -> AxisFit:
    """Least squares of one axis on the kept rows (``design(terms)``: the (N, p) basis), its cross-validation,
    adequacy and, when temperature and time are confounded, the alternative reading."""
    X = design(terms)
    beta, r, XtX_inv = _ls(X[kept], y[kept])
    n, p = int(kept.sum()), len(terms)
    scale = float(np.sqrt(np.sum(r**2) / (n - p)))
    e, f = _cross_validation(X, y, kept, order)
    cv_chi2 = float(np.sum(e**2 / f) / scale**2)
    ordered = (y - X @ beta)[order[kept[order]]]
    lag1 = float(np.sum(ordered[1:] * ordered[:-1]) / np.sum(ordered**2))
    adequacy = {
        "lag1_autocorrelation": lag1,
        "lag1_p": float(2 * ndtr(-abs(lag1) * np.sqrt(n))),
        "cv_chi2": cv_chi2,
        "cv_dof": n,
        "cv_p": float(chdtrc(n, cv_chi2)),
    }
    alternative = None
    if confounded and ("T" in terms) != ("time" in terms):
        swapped = tuple("time" if t == "T" else "T" if t == "time" else t for t in terms)
        alt_beta = _ls(design(swapped)[kept], y[kept])[0]
        alternative = {"terms": list(swapped), "coefficients": dict(zip(swapped, alt_beta.tolist(), strict=True))}
    return AxisFit(
        terms=tuple(terms),
        coefficients=beta,
        covariance=scale**2 * XtX_inv,
        scale=scale,
        cv_scale=float(np.sqrt(np.mean(e**2 / f))),
        rms=float(np.sqrt(np.mean(r**2))),
        adequacy=adequacy,
        candidates=candidates,
        alternative=alternative,
    )


def _adequacy_reasons(axis: str, fit: AxisFit, n_axes: int) -> list[str]:
    level = COLLIMATION_ADEQUACY_P / (2 * n_axes)
    a, reasons = fit.adequacy, []
    if a["lag1_p"] < level:
        reasons.append(
            f"{axis}: residuals correlated in time order (lag-1 r = {a['lag1_autocorrelation']:.2f}, "
            f"p = {a['lag1_p']:.1e}): a drift or an effect the terms miss"
        )
    if a["cv_p"] < level:
        reasons.append(
            f"{axis}: held-out blocks disagree with the fit (CV chi-square {a['cv_chi2']:.0f} on {a['cv_dof']}, "
            f"p = {a['cv_p']:.1e}): the model does not carry over in time"
        )
    return reasons


def _temperature_time_r(data: CollimationData, kept: np.ndarray) -> float | None:
    if data.time_s is None or np.ptp(data.temperature_c[kept]) == 0 or np.ptp(data.time_s[kept]) == 0:
        return None
    return float(np.corrcoef(data.temperature_c[kept], data.time_s[kept])[0, 1])


def _ranges(data: CollimationData, kept: np.ndarray, days) -> dict[str, list[float]]:
    ranges = {
        "elevation_deg": [float(data.elevation_deg[kept].min()), float(data.elevation_deg[kept].max())],
        "temperature_c": [float(data.temperature_c[kept].min()), float(data.temperature_c[kept].max())],
    }
    if days is not None:
        ranges["time_days"] = [float(days[kept].min()), float(days[kept].max())]
    return ranges
