"""Cross-validation of a calibration: predict each fold from a refit without it (docs/estimator.md, "Accuracy").

Folds are the combined sessions (leave-one-session-out), or for one session
:data:`K_FOLDS` contiguous blocks in sample order. Each refit is one
Gauss-Newton step from the solution with the fold's information and gradient
removed (``H_-F = H - H_F``, ``delta = -H_-F^-1 (g - g_F)``), the exact refit of
the linearised problem (checked against iterated refits in the tests); unknowns
the fold alone informs (its own ``base_T_tracker``) stay at the solution, so a
tracker-frame figure is modulo that session's re-framing. The estimate is never
changed.

For the fold's kept components the predicted whitened residual is
``e_F + A_F delta`` with covariance ``I + A_F H_-F^-1 A_F^T`` under an adequate
model: the sum of ``e^T (I + A Sigma A^T)^-1 e`` over the folds (Woodbury) is
chi-square with the kept components as degrees of freedom. In mm, per clean
held-out sample, the squared pose misfit less the noise's and the refit's
parameter uncertainty's share estimates the model error the covariance cannot
see (``model_*_ms``; about zero when the model is adequate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc

from factors.problem.linearized import Linearized
from factors.terms.fit import check_terms
from factors.thresholds import HELD_SHARE, K_FOLDS
from kinematics.campaign import session_slices
from kinematics.condition_plan import per_leg_functions
from kinematics.errors import InputError


@dataclass(frozen=True, kw_only=True)
class CrossValidation:
    """What the folds' predictions say (module docstring).

    Attributes:
        basis: ``"leave-one-session-out"`` or ``"k-fold in sample order"``; folds: how many.
        position_mm, orientation_deg: RMS command misfit of the held-out clean samples with the noise removed
            (the refits' prediction error).
        model_position_ms, model_orientation_ms: the part of it beyond what the refits' covariance predicts
            (mm^2, rad^2; may come out negative), and their standard errors ``*_se``.
        chi2, dof, p_value: the joint test of the predictions.
        n_samples: clean held-out samples behind the mm figures.
        observed_position_ms, observed_orientation_ms: the raw mean squared pose misfit of those samples, noise
            included (mm^2, rad^2): what term sets are compared by (:mod:`factors.terms.selection`).
    """

    basis: str
    folds: int
    position_mm: float
    orientation_deg: float
    model_position_ms: float
    model_position_se: float
    model_orientation_ms: float
    model_orientation_se: float
    chi2: float
    dof: int
    p_value: float
    n_samples: int
    observed_position_ms: float = float("nan")
    observed_orientation_ms: float = float("nan")

    def to_dict(self) -> dict:
        """JSON form (mm, deg; the model-error terms as RMS figures, negative part clipped)."""
        return {
            "basis": self.basis,
            "folds": self.folds,
            "chi2": self.chi2,
            "dof": self.dof,
            "p_value": self.p_value,
            "samples": self.n_samples,
            "model_error_position_mm": float(np.sqrt(max(self.model_position_ms, 0.0))),
            "model_error_orientation_deg": float(np.rad2deg(np.sqrt(max(self.model_orientation_ms, 0.0)))),
            "held_out_rms_position_mm": float(np.sqrt(self.observed_position_ms)),
            "held_out_rms_orientation_deg": float(np.rad2deg(np.sqrt(self.observed_orientation_ms))),
        }


def folds(lin: Linearized) -> tuple[str, list[np.ndarray], str | None]:
    """(basis, sample rows per fold, reason when there are too few usable folds)."""
    session = lin.problem.session
    if session.n_sessions > 1:
        needed = per_leg_functions(lin.problem.layout.terms) + 1
        if session.n_sessions < needed:
            return (
                "leave-one-session-out",
                [],
                (
                    f"{session.n_sessions} sessions leave no redundancy for session effects: each leg has "
                    f"{needed - 1} per-session constants the model fits (offset"
                    + (", cos el, sin el" if lin.problem.layout.gravity else "")
                    + (", temperature" if lin.problem.layout.thermal else "")
                    + f"), so a refit without one session is not determined; measure at {needed + 1} or more "
                    "conditions (subcal design --conditions)"
                ),
            )
        slices = session_slices(session)
        usable = [rows for rows in slices if _terms_identified(lin, rows)]
        if len(usable) < 2:
            return "leave-one-session-out", [], "fewer than two sessions can be left out with the terms identified"
        return "leave-one-session-out", usable, None
    n = session.n_samples
    if n < K_FOLDS * lin.problem.min_samples / (K_FOLDS - 1) + K_FOLDS:
        return "k-fold in sample order", [], f"{n} samples are too few for {K_FOLDS}-fold cross-validation"
    return "k-fold in sample order", np.array_split(np.arange(n), K_FOLDS), None


def _terms_identified(lin: Linearized, rows: np.ndarray) -> bool:
    """Whether the samples without ``rows`` still identify the condition terms (their conditions suffice)."""
    problem = lin.problem
    if not problem.layout.terms:
        return True
    keep = np.ones(problem.n_samples, bool)
    keep[rows] = False
    from dataclasses import replace

    rest = replace(problem.session, conditions=problem.session.conditions[keep], session_index=None)
    try:
        check_terms(rest, problem.layout.terms)
    except InputError:
        return False
    return True


def cross_validate(lin: Linearized) -> tuple[CrossValidation | None, str | None]:
    """The cross-validation of a solved problem, or (None, the reason) when it cannot be done."""
    basis, fold_rows, reason = folds(lin)
    if reason is not None:
        return None, reason
    parts = [_fold(lin, rows) for rows in fold_rows]
    chi2 = float(sum(p.chi2 for p in parts))
    dof = int(sum(p.dof for p in parts))
    n = int(sum(p.n for p in parts))
    if n < 2 or dof == 0:
        return None, "no clean held-out samples"
    total = {key: sum(getattr(p, key) for p in parts) for key in ("observed", "noise", "parameter", "variance")}
    excess = (total["observed"] - total["noise"] - total["parameter"]) / n
    se = np.sqrt(total["variance"]) / n
    misfit = np.maximum((total["observed"] - total["noise"]) / n, 0.0)
    return CrossValidation(
        basis=basis,
        folds=len(fold_rows),
        position_mm=float(np.sqrt(misfit[0])),
        orientation_deg=float(np.rad2deg(np.sqrt(misfit[1]))),
        model_position_ms=float(excess[0]),
        model_position_se=float(se[0]),
        model_orientation_ms=float(excess[1]),
        model_orientation_se=float(se[1]),
        chi2=chi2,
        dof=dof,
        p_value=float(chdtrc(dof, chi2)),
        n_samples=n,
        observed_position_ms=float(total["observed"][0] / n),
        observed_orientation_ms=float(total["observed"][1] / n),
    ), None


@dataclass(frozen=True)
class _FoldSums:
    """One fold's sums over its clean samples, each (2,) for [position mm^2, orientation rad^2]: the observed
    squared pose misfit, its expectation from the noise and from the refit's parameter uncertainty, and its
    variance under an adequate model; and the fold's chi-square over its kept components."""

    chi2: float
    dof: int
    n: int
    observed: np.ndarray
    noise: np.ndarray
    parameter: np.ndarray
    variance: np.ndarray


def fold_refit(lin: Linearized, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The refit without the samples ``rows``: ((n_u,) free unknowns, (f,) their step from the solution, (f, f)
    the refit's information), one Gauss-Newton step (module docstring)."""
    H_F, g_F = lin.fold_information(rows)
    data_rest = np.diag(lin.H - lin.problem.prior_information - H_F)
    free = ~((np.diag(H_F) > 0) & (data_rest <= HELD_SHARE * np.diag(H_F)))
    Hf = (lin.H - H_F)[np.ix_(free, free)]
    return free, -np.linalg.solve(Hf, (lin.g - g_F)[free]), Hf


def held_out_misfit(lin: Linearized) -> tuple[np.ndarray | None, str | None]:
    """((2,) the raw mean squared pose misfit of the held-out clean samples, [mm^2, rad^2]: what
    :func:`cross_validate` reports as ``observed_*_ms``, without its statistics; or None, the reason)."""
    _, fold_rows, reason = folds(lin)
    if reason is not None:
        return None, reason
    total, n = np.zeros(2), 0
    for rows in fold_rows:
        *_, e = _predicted(lin, rows)
        clean = lin.clean[rows]
        d = np.einsum("nij,nj->ni", lin.K[rows][clean], e[clean])  # pose misfit, mm and rad
        total += [np.sum(d[:, :3] ** 2), np.sum(d[:, 3:] ** 2)]
        n += int(clean.sum())
    return (total / n, None) if n >= 2 else (None, "no clean held-out samples")


def _predicted(lin: Linearized, rows: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
    """The refit without fold ``rows`` (:func:`fold_refit`: (free, refit information)), the fold's Jacobian over
    the free unknowns (n, 6, f) and its predicted whitened residuals (n, 6)."""
    free, delta, Hf = fold_refit(lin, rows)
    A = lin.A[rows][:, :, free]  # (n, 6, f)
    return (free, Hf), A, lin.e[rows] + A @ delta


def _fold(lin: Linearized, rows: np.ndarray) -> _FoldSums:
    """The sums of one fold (module docstring)."""
    (_, Hf), A, e = _predicted(lin, rows)
    kept = lin.kept[rows]
    Ak, ek = A[kept], e[kept]  # kept components, (m, f) and (m,)
    b = Ak.T @ ek
    chi2 = float(ek @ ek - b @ np.linalg.solve(Hf + Ak.T @ Ak, b)) / lin.s2
    clean = lin.clean[rows]
    K, Ac = lin.K[rows][clean], A[clean]
    d = np.einsum("nij,nj->ni", K, e[clean])  # pose misfit, mm and rad
    Sigma = np.linalg.inv(Hf)
    sums = {key: np.zeros(2) for key in ("observed", "noise", "parameter", "variance")}
    for g, axes in enumerate((slice(0, 3), slice(3, 6))):
        # |d_axes|^2 = e^T M e with M_n = K_n^T P K_n; e ~ N(0, s2 (I + A Sigma A^T)) when the model is adequate
        M = np.einsum("nai,naj->nij", K[:, axes], K[:, axes])
        MA = M @ Ac
        AMA = np.einsum("nia,nib->ab", Ac, MA)
        AM2A = np.einsum("nia,nib->ab", MA, MA)  # A^T M M A, M symmetric
        sums["observed"][g] = np.sum(d[:, axes] ** 2)
        sums["noise"][g] = lin.s2 * np.trace(M, axis1=1, axis2=2).sum()
        sums["parameter"][g] = lin.s2 * np.trace(Sigma @ AMA)
        SA = Sigma @ AMA
        trace_sq = np.einsum("nij,nji->", M, M) + 2.0 * np.trace(Sigma @ AM2A) + np.trace(SA @ SA)
        sums["variance"][g] = 2.0 * lin.s2**2 * trace_sq
    return _FoldSums(chi2, int(kept.sum()), int(clean.sum()), **sums)
