"""Residual structure tests: does the kept set show an effect the model lacks? (docs/estimator.md, "Adequacy").

Each test asks one question of the whitened residuals at the solution and
names the likely unmodelled effect when the answer is yes:

* score (Lagrange-multiplier) tests of a candidate leg-length effect ``d = X beta``
  the model does not have (whitened columns ``X``, N x 6 x q): with the score
  ``u = X^T e``, the efficient information ``I = X^T X - X^T A H^-1 A^T X``
  (what the model's own unknowns cannot absorb), ``u^T I^+ u / s^2`` is
  chi-square with rank(I) degrees of freedom when beta = 0 (directions of which the
  model absorbs all but :data:`MIN_UNABSORBED` are left out: they carry no power,
  only degrees of freedom):

  - ``session_offsets``: per-session leg-length constants (a condition effect the
    terms lack, or a change between sessions);
  - ``leg_load``: the legs' axial load from a payload's weight (a common compliance,
    centre of mass free; :mod:`kinematics.statics`): gravity acting through statics;
  - ``height_gravity``: a per-leg gravity curve that grows with the platform's height;
  - ``sample_order_trend``: a pose offset growing linearly through each session
    (the instrument drifting during it);

* ``autocorrelation``: lag-1 autocorrelation of each component in sample order
  (Ljung-Box, ``sum n r1^2``): drift, or a slow change during a session;
* ``rms_trend``: the squared residuals of the position (orientation) components
  against elevation and temperature (Koenker's studentised Breusch-Pagan test,
  ``n R^2``): a condition term missing or of the wrong form.

Tests are run only where the data can answer them (conditions for the condition
tests, several sessions for the session test). Every p-value is reported; a
test is *significant* below ``ADEQUACY_LEVEL`` divided by the number of tests run
(Bonferroni), so that the family's false-alarm rate on an adequate model is
about ``ADEQUACY_LEVEL``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc

from factors.problem.linearized import Linearized
from factors.thresholds import LSTSQ_RCOND, MIN_UNABSORBED
from kinematics.campaign import session_slices
from kinematics.geometry import workspace_for
from kinematics.parameters import N_LEGS
from kinematics.statics import load_basis

EFFECTS = {
    "session_offsets": "per-session leg-length changes that no term explains (a condition effect the terms "
    "lack, or the machine changing between sessions)",
    "leg_load": "leg lengths that follow the legs' axial load (gravity acting through the platform's statics: "
    "leg compliance under the payload)",
    "height_gravity": "a gravity effect that depends on the platform's height (a pose-dependent sag)",
    "sample_order_trend": "a trend of the residuals in sample order (the instrument drifting during a session, or "
    "the legs warming: a common growth of the legs reads much like a pose drift)",
    "autocorrelation": "residuals correlated from one sample to the next (drift or a slow change during a "
    "session, or poses measured along a path with a pose-dependent effect)",
    "rms_trend_position": "position residuals whose size changes with elevation or temperature (a condition "
    "term missing or of the wrong form)",
    "rms_trend_orientation": "orientation residuals whose size changes with elevation or temperature (a "
    "condition term missing or of the wrong form)",
}


@dataclass(frozen=True, kw_only=True)
class StructureTest:
    """One test's outcome.

    Attributes:
        name: a key of :data:`EFFECTS`; effect: its sentence.
        statistic, dof, p_value: chi-square statistic, degrees of freedom, p-value.
        significant: p below the family's Bonferroni level; level: that level.
        explained_position_ms, explained_orientation_ms: for score tests, the mean squared pose misfit (mm^2,
            rad^2) the candidate effect explains beyond what noise explains (0 otherwise).
        parameter_bias: (n_u,) for score tests, the change of the unknowns the estimated effect caused (what the
            model absorbed of it, shrunk as the explained part), or None.
        coefficients: (q,) for score tests, the effect's estimated coefficients in the columns' units (mm of leg
            per unit of the candidate's variable; ``sample_order_trend``: the pose drift over each session, mm and
            rad), shrunk likewise, or None.
        columns: the candidate's column count (its dof before the model absorbed some of them).
        explained_by: the name of a test whose effect explains this one's data, this one adding nothing to it
            (``legs_warming`` against a pose drift): not significant whatever its p-value; None otherwise.
        alike: the name of a test whose effect explains this one's data as well (the two not told apart): the
            prediction counts the larger of their model errors; None otherwise.
    """

    name: str
    effect: str
    statistic: float
    dof: int
    p_value: float
    significant: bool = False
    level: float = 0.0
    explained_position_ms: float = 0.0
    explained_orientation_ms: float = 0.0
    parameter_bias: np.ndarray | None = None
    coefficients: np.ndarray | None = None
    columns: int = 0
    explained_by: str | None = None
    alike: str | None = None

    def to_dict(self) -> dict:
        """JSON form."""
        keys = ("name", "effect", "statistic", "dof", "p_value", "significant", "level")
        return {k: getattr(self, k) for k in keys}


def efficient_information(lin: Linearized, X: np.ndarray) -> np.ndarray:
    """(q, q) ``X^T W X - X^T W A H^-1 A^T W X`` of whitened columns ``X`` (N, 6, q), ``W`` the component
    weights: what the model's own unknowns leave of the columns' information."""
    Xw = (np.sqrt(lin.w)[:, :, None] * X).reshape(-1, X.shape[2])
    XA = (lin.w[:, :, None] * X).reshape(-1, X.shape[2]).T @ lin.A.reshape(-1, lin.A.shape[2])
    return Xw.T @ Xw - XA @ np.linalg.solve(lin.H, XA.T)


def conditional_columns(lin: Linearized, X: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(N, 6, q) columns ``X - Z B`` whose score test is that of ``X`` (N, 6, q) with the nuisance effect ``Z``
    (N, 6, r) estimated: ``B = I_ZZ^+ I_ZX`` in the efficient information (:func:`efficient_information`), so
    that what ``Z`` explains (and the model with it) does not count for ``X``."""
    q = X.shape[2]
    info = efficient_information(lin, np.concatenate([X, Z], axis=2))
    B = np.linalg.lstsq(info[q:, q:], info[q:, :q], rcond=LSTSQ_RCOND)[0]
    return X - Z @ B


def score_test(lin: Linearized, name: str, X: np.ndarray, effect: str | None = None) -> StructureTest | None:
    """The score test of the candidate effect with whitened columns ``X`` (N, 6, q); None when the model's own
    unknowns absorb it entirely (no redundancy for it). ``effect``: its sentence (default ``EFFECTS[name]``)."""
    sw = np.sqrt(lin.w)
    Xw = (sw[:, :, None] * X).reshape(-1, X.shape[2])
    ew = (sw * lin.e).reshape(-1)
    scale = np.sqrt(np.einsum("ij,ij->j", Xw, Xw))
    scale[scale == 0] = 1.0
    Xw = Xw / scale
    # (sqrt(w) X)^T (sqrt(w) A) as (w X)^T A: no weighted copy of A (N, 6, n_u), ~0.2 GB at 100,000 samples
    XA = ((lin.w[:, :, None] * X).reshape(-1, X.shape[2]) / scale).T @ lin.A.reshape(-1, lin.A.shape[2])
    HinvAX = np.linalg.solve(lin.H, XA.T)
    info = Xw.T @ Xw - XA @ HinvAX
    evals, evecs = np.linalg.eigh(0.5 * (info + info.T))
    keep = evals > MIN_UNABSORBED  # the columns have unit norm: an eigenvalue is the share the model leaves
    if not keep.any():
        return None
    u = Xw.T @ ew
    z = evecs[:, keep].T @ u
    statistic = float(np.sum(z**2 / evals[keep])) / lin.s2
    dof = int(keep.sum())
    beta = evecs[:, keep] @ (z / evals[keep])
    # the effect's unabsorbed part at the samples, whitened, then in mm and rad
    part = (X.reshape(-1, X.shape[2]) / scale) @ beta - (lin.A.reshape(-1, lin.A.shape[2]) @ (HinvAX @ beta))
    pose = lin.pose_space(part.reshape(-1, N_LEGS), np.arange(lin.e.shape[0]))
    shrink = max(0.0, 1.0 - dof / statistic) if statistic > 0 else 0.0  # the share beyond noise
    return StructureTest(
        name=name,
        effect=EFFECTS[name] if effect is None else effect,
        statistic=statistic,
        dof=dof,
        p_value=float(chdtrc(dof, statistic)),
        explained_position_ms=shrink * float(np.mean(np.sum(pose[:, :3] ** 2, axis=1))),
        explained_orientation_ms=shrink * float(np.mean(np.sum(pose[:, 3:] ** 2, axis=1))),
        parameter_bias=-np.sqrt(shrink) * (HinvAX @ beta),
        coefficients=np.sqrt(shrink) * beta / scale,
        columns=X.shape[2],
    )


def leg_columns(lin: Linearized, d: np.ndarray) -> np.ndarray:
    """Whitened columns (N, 6, q) of leg-length effects ``d`` (N, 6, q) mm."""
    return np.einsum("nij,njq->niq", lin.problem.W, d)


def candidate_effects(lin: Linearized) -> dict[str, np.ndarray]:
    """Leg-space columns (N, 6, q) mm of each candidate effect these data can test (module docstring)."""
    problem = lin.problem
    session = problem.session
    n = problem.n_samples
    out: dict[str, np.ndarray] = {}
    slices = session_slices(session)
    if len(slices) > 1:
        d = np.zeros((n, N_LEGS, N_LEGS * len(slices)))
        for s, rows in enumerate(slices):
            for i in range(N_LEGS):
                d[rows, i, N_LEGS * s + i] = 1.0
        out["session_offsets"] = d
    conditions = session.conditions
    poses = problem.base_frame_poses(lin.state)
    if conditions is not None and np.ptp(conditions[:, 0]) > 0:
        model = problem.nominal.with_parameters(problem.layout.static_part(lin.state.theta))
        out["leg_load"] = load_basis(model, poses, conditions[:, 0])
        el = np.deg2rad(conditions[:, 0])
        reference = np.deg2rad(problem.reference[0] if problem.reference is not None else conditions[:, 0].mean())
        height = (poses[:, 2] - problem.nominal.home_pose[2]) / workspace_for(problem.nominal).half_range_mm[2]
        curves = np.stack([np.cos(el) - np.cos(reference), np.sin(el) - np.sin(reference)], axis=1)
        d = np.zeros((n, N_LEGS, 2 * N_LEGS))
        for i in range(N_LEGS):
            d[:, i, 2 * i : 2 * i + 2] = height[:, None] * curves
        out["height_gravity"] = d
    out["sample_order_trend"] = sample_order_trend(lin)
    return out


def sample_order_trend(lin: Linearized) -> np.ndarray:
    """(N, 6, 6 per session) leg-space columns (mm) of a pose offset growing linearly through each session."""
    slices = session_slices(lin.problem.session)
    trend = np.zeros((lin.problem.n_samples, N_LEGS, 6 * len(slices)))
    J = lin.problem.measurement_J  # a pose offset delta moves the model's legs by J delta
    for s, rows in enumerate(slices):
        if rows.size > 2:
            t = np.linspace(-0.5, 0.5, rows.size)
            trend[rows, :, 6 * s : 6 * s + 6] = t[:, None, None] * J[rows]
    return trend


def lag1_portmanteau(series: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, int]:
    """Box-Pierce statistic at lag 1 summed over series: ``sum n_pairs r1^2`` with one dof per series.

    Each item is ``(values (n,), kept (n,) bool)``: the mean and the variance are those of the kept values, and
    a pair counts when both of its samples are kept (series with fewer than 10 pairs, or constant, are skipped).
    With every value kept this is statsmodels' ``acorr_ljungbox(x, lags=[1], boxpierce=True)`` Box-Pierce
    statistic times ``(n - 1) / n`` (the pairs, not the samples, weigh ``r1``; the test checks both against it).
    """
    statistic, dof = 0.0, 0
    for values, kept in series:
        pair = kept[1:] & kept[:-1]
        if pair.sum() < 10:
            continue
        centred = values - values[kept].mean()
        variance = np.sum(centred[kept] ** 2)
        if variance <= 0:  # a constant series (every sample at one pose) says nothing of its correlation
            continue
        r1 = np.sum((centred[1:] * centred[:-1])[pair]) / variance
        statistic += pair.sum() * r1**2
        dof += 1
    return float(statistic), dof


def autocorrelation_test(lin: Linearized) -> StructureTest | None:
    """Ljung-Box (Box-Pierce form) at lag 1 of each component of each session (kept pairs of consecutive
    samples): :func:`lag1_portmanteau`."""
    series = [
        (lin.e[rows][:, c], lin.kept[rows][:, c]) for rows in session_slices(lin.problem.session) for c in range(6)
    ]
    statistic, dof = lag1_portmanteau(series)
    if dof == 0:
        return None
    return StructureTest(
        name="autocorrelation",
        effect=EFFECTS["autocorrelation"],
        statistic=statistic,
        dof=dof,
        p_value=float(chdtrc(dof, statistic)),
    )


def koenker_lm(y: np.ndarray, Z: np.ndarray) -> float | None:
    """Koenker's studentised Breusch-Pagan statistic ``n R^2`` of ``y`` (n,) (squared residuals) regressed on
    ``Z`` (n, k) (with its constant column); None when ``y`` does not vary. statsmodels'
    ``het_breuschpagan(sqrt(y), Z, robust=True)`` (the test compares them)."""
    fit, *_ = np.linalg.lstsq(Z, y, rcond=None)
    rest = y - Z @ fit
    total = np.sum((y - y.mean()) ** 2)
    if total <= 0:
        return None
    return float(y.size * (1.0 - rest @ rest / total))


def rms_trend_tests(lin: Linearized) -> list[StructureTest]:
    """Koenker's Breusch-Pagan test of the squared residuals of each group on elevation and temperature."""
    conditions = lin.problem.session.conditions
    if conditions is None:
        return []
    varying = [c for c in range(2) if np.unique(np.round(conditions[:, c], 6)).size >= 3]
    if not varying:
        return []
    out = []
    for name, columns in (("rms_trend_position", slice(0, 3)), ("rms_trend_orientation", slice(3, 6))):
        kept = lin.kept[:, columns]
        rows = kept.any(axis=1)
        y = np.where(kept, lin.e[:, columns] ** 2, 0.0).sum(axis=1)[rows] / kept.sum(axis=1)[rows]
        Z = np.column_stack([np.ones(rows.sum()), conditions[rows][:, varying]])
        statistic = koenker_lm(y, Z)
        if statistic is None:
            continue
        out.append(
            StructureTest(
                name=name,
                effect=EFFECTS[name],
                statistic=statistic,
                dof=len(varying),
                p_value=float(chdtrc(len(varying), statistic)),
            )
        )
    return out


def structure_tests(lin: Linearized) -> list[StructureTest]:
    """Every test these data can answer (module docstring), unflagged (the caller sets the family level)."""
    tests = []
    for name, d in candidate_effects(lin).items():
        test = score_test(lin, name, leg_columns(lin, d))
        if test is not None:
            tests.append(test)
    auto = autocorrelation_test(lin)
    return tests + ([auto] if auto is not None else []) + rms_trend_tests(lin)
