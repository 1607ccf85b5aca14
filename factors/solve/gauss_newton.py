"""The one Gauss-Newton / IRLS kernel of the estimator, with a termination status.

Minimises, over the free unknowns x of a :class:`factors.problem.core.CalibrationProblem`,

    F(x) = sum_{n,c} rho(e_nc(x)) + (x - m)^T P (x - m) / 2,

``e`` (N, 6) the whitened leg residuals, ``rho`` the loss (:class:`Loss`: least squares with fixed
per-component weights, Huber or Tukey) and ``P``, ``m`` the priors (and gauge). Each linearisation is
solved by iteratively reweighted least squares (at most ``max_reweightings`` solves, to ``tol``), the
step is kept only if it does not raise ``F`` (else halved, at most ``MAX_HALVINGS`` times), and the
problem is relinearised until a step is below ``tol``. With ``kept_set_c`` the weights are the kept
set ``|e| <= c`` (0/1), decided again at each solution until it no longer changes.

Like SciPy's ``least_squares``, the outcome carries a ``status`` and a message
(:data:`TERMINATION_MESSAGES`) instead of raising: only ``CONVERGED`` is a tolerance-based stop.
Every stage that iterates (robust weights, the LM stage's kept set, re-registration, the term
refits) goes through :func:`solve`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from factors.problem.core import CalibrationProblem, State
from factors.problem.normal_equations import apply_jacobian, normal_equations
from factors.thresholds import (
    COST_INCREASE_TOL,
    DIVISION_FLOOR,
    MAX_HALVINGS,
    MAX_RESELECTIONS,
    STEP_TOL,
)

CONVERGED = 1
ITERATION_LIMIT = 0
REWEIGHTING_LIMIT = -1
COULD_NOT_DECREASE = -2
UNSETTLED = -3
SINGULAR = -4
STALLED = -5

TERMINATION_MESSAGES = {
    CONVERGED: "converged: the last step was below the tolerance",
    ITERATION_LIMIT: "iteration limit: the relinearisations ran out before the step fell below the tolerance",
    REWEIGHTING_LIMIT: "step limit: the weights of the last linearisation did not settle within the reweightings",
    COULD_NOT_DECREASE: "could not decrease the cost: no step along the Gauss-Newton direction lowers it",
    UNSETTLED: "kept set unsettled: components still crossed the rejection threshold at the last reselection",
    SINGULAR: "the normal equations are singular or not finite: no step is defined",
    STALLED: "stalled: the error decrease fell below the tolerance away from the optimum",
}


@dataclass(frozen=True, kw_only=True)
class Termination:
    """Why a solve stopped.

    Attributes:
        status: one of the module's status codes (``CONVERGED`` is the only tolerance-based stop).
        message: the :data:`TERMINATION_MESSAGES` entry, with details.
        solves: linear solves over all linearisations.
        linearizations: linearisations used.
        reselections: times the kept set was decided again.
    """

    status: int
    message: str
    solves: int = 0
    linearizations: int = 0
    reselections: int = 0

    @property
    def converged(self) -> bool:
        """Only a stop by the tolerance counts."""
        return self.status == CONVERGED

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {**self.__dict__, "converged": self.converged}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> Termination:
        """Read :meth:`to_dict`'s form."""
        return cls(
            status=int(doc["status"]),
            message=str(doc.get("message", "")),
            solves=int(doc.get("solves", 0)),
            linearizations=int(doc.get("linearizations", 0)),
            reselections=int(doc.get("reselections", 0)),
        )


@dataclass(frozen=True)
class Loss:
    """A per-component loss of whitened residuals.

    Attributes:
        kind: ``"fixed"`` (least squares with the fixed (N, 6) ``weights``), ``"huber"`` or ``"tukey"`` per
            component, or ``"huber-norm"`` (Huber on each sample's 6-D whitened norm, GTSAM's robust factor).
        threshold: Huber's k or Tukey's c (whitened units).
        weights: (N, 6) the fixed weights (kind ``"fixed"``).
    """

    kind: str
    threshold: float = 1.0
    weights: np.ndarray | None = None

    def weight(self, e: np.ndarray) -> np.ndarray:
        """(N, 6) IRLS weights ``rho'(e) / e`` at whitened residuals ``e`` (N, 6)."""
        if self.kind == "fixed":
            return self.weights
        if self.kind == "huber-norm":
            norms = np.linalg.norm(e, axis=-1, keepdims=True)
            return np.broadcast_to(np.minimum(1.0, self.threshold / np.maximum(norms, DIVISION_FLOOR)), e.shape).copy()
        a = np.abs(e)
        if self.kind == "huber":
            return np.where(a <= self.threshold, 1.0, self.threshold / np.maximum(a, DIVISION_FLOOR))
        t = np.clip(1.0 - (e / self.threshold) ** 2, 0.0, None)
        return t * t

    def rho(self, e: np.ndarray) -> float:
        """``sum rho(e)`` over all components (the data part of the cost)."""
        if self.kind == "fixed":
            return float(0.5 * np.sum(self.weights * e**2))
        a, k = np.abs(e), self.threshold
        if self.kind == "huber-norm":
            a = np.linalg.norm(e, axis=-1)
            return float(np.sum(np.where(a <= k, 0.5 * a**2, k * a - 0.5 * k * k)))
        if self.kind == "huber":
            return float(np.sum(np.where(a <= k, 0.5 * e**2, k * a - 0.5 * k * k)))
        inside = np.clip(1.0 - (e / k) ** 2, 0.0, None)
        return float(np.sum(k * k / 6.0 * (1.0 - inside**3)))

    @property
    def fixed(self) -> bool:
        """Fixed weights: one solve per linearisation."""
        return self.kind == "fixed"


def kept_components(e: np.ndarray, c: float) -> np.ndarray:
    """(N, 6) binary weights: 1 where the whitened residual is within ``c``, else 0."""
    return (np.abs(e) <= c).astype(float)


@dataclass(frozen=True)
class KernelResult:
    """The outcome of :func:`solve`: the state, the (N, 6) weights at it, and the termination."""

    state: State
    weights: np.ndarray
    termination: Termination


class _Objective:
    """The cost and the normal equations of a problem for one loss, over the free unknowns."""

    def __init__(self, problem: CalibrationProblem, free: np.ndarray | None, priors: bool):
        self.problem = problem
        self.free = np.ones(problem.n_unknowns, bool) if free is None else free
        self.P = problem.prior_information if priors else np.zeros((problem.n_unknowns,) * 2)
        self.offset = problem.prior_offset

    def prior_cost(self, state: State) -> float:
        x = state.prior_vector() - self.offset
        return float(0.5 * x @ self.P @ x)

    def cost(self, loss: Loss, e: np.ndarray, state: State) -> float:
        return loss.rho(e) + self.prior_cost(state)

    def step(self, ev, e: np.ndarray, w: np.ndarray, x: np.ndarray, rcond: float | None) -> np.ndarray | None:
        """The full-space step of the weighted linearisation (zero on the fixed unknowns), or None if singular."""
        sw = np.sqrt(w)
        H, g = normal_equations(sw[:, :, None] * self.problem.W, ev.G, ev.P, sw * e)
        f = self.free
        H, g = (H + self.P)[np.ix_(f, f)], (g + self.P @ x)[f]
        d = np.zeros(self.problem.n_unknowns)
        try:
            if rcond is None:
                d[f] = -np.linalg.solve(H, g)
            else:  # equilibrated first: the cut-off is relative, and the units (mm, 1/K) span 1e10 in H
                s = 1.0 / np.sqrt(np.maximum(np.diag(H), np.finfo(float).tiny))
                d[f] = -s * np.linalg.lstsq(s[:, None] * H * s[None, :], s * g, rcond=rcond)[0]
        except np.linalg.LinAlgError:
            return None
        return d if np.all(np.isfinite(d)) else None


def solve(
    problem: CalibrationProblem,
    state: State,
    loss: Loss,
    *,
    free: np.ndarray | None = None,
    tol: float = STEP_TOL,
    max_linearizations: int = 8,
    max_reweightings: int = 100,
    kept_set_c: float | None = None,
    max_reselections: int = MAX_RESELECTIONS,
    priors: bool = True,
    rcond: float | None = None,
) -> KernelResult:
    """Minimise the robust cost of the module docstring from ``state``.

    Args:
        problem: the calibration problem (its current noise whitens).
        state: the start.
        loss: the loss; with ``kept_set_c`` its weights are replaced by the kept set.
        free: (n_unknowns,) bool, the unknowns that move (default all); the others stay.
        tol: step tolerance (mm, rad) ending a linearisation's reweighting and the relinearisation.
        max_linearizations: relinearisations at most.
        max_reweightings: IRLS solves per linearisation at most (one for fixed weights).
        kept_set_c: decide the kept set ``|e| <= c`` at the start and again at each solution.
        max_reselections: times the kept set may be decided again.
        priors: include the problem's priors and gauge.
        rcond: solve by least squares with this cut-off (a weak remainder cannot stop the solve).

    Returns:
        A :class:`KernelResult`; its termination says whether the stop was by the tolerance.
    """
    objective = _Objective(problem, free, priors)
    if kept_set_c is None:
        return _minimise(objective, state, loss, tol, max_linearizations, max_reweightings, rcond)
    total = Termination(status=CONVERGED, message="", solves=0, linearizations=0, reselections=0)
    weights = kept_components(problem.whitened(state), kept_set_c)
    for reselection in range(max_reselections + 1):
        out = _minimise(objective, state, Loss("fixed", weights=weights), tol, max_linearizations, 1, rcond)
        state = out.state
        total = _add(total, out.termination, reselection)
        settled = kept_components(problem.whitened(state), kept_set_c)
        changed = int(np.sum(settled != weights))
        if not out.termination.converged or changed == 0:
            return KernelResult(state, weights, total)
        weights = settled
    message = f"{TERMINATION_MESSAGES[UNSETTLED]} ({changed} components after {max_reselections} reselections)"
    return KernelResult(state, weights, replace(total, status=UNSETTLED, message=message))


def _add(total: Termination, last: Termination, reselections: int) -> Termination:
    return Termination(
        status=last.status,
        message=last.message,
        solves=total.solves + last.solves,
        linearizations=total.linearizations + last.linearizations,
        reselections=reselections,
    )


def _minimise(objective: _Objective, state, loss: Loss, tol, max_linearizations, max_reweightings, rcond):
    """Relinearise, reweight and step until a step is below ``tol`` (see :func:`solve`)."""
    problem = objective.problem
    solves = 0
    status, detail = ITERATION_LIMIT, ""
    for linearization in range(1, max_linearizations + 1):
        ev = problem.evaluate(state, want_jacobian=True)
        e0 = problem.whiten(ev.r)
        cost0 = objective.cost(loss, e0, state)
        x = state.prior_vector() - objective.offset
        d, w, settled = np.zeros(problem.n_unknowns), loss.weight(e0), loss.fixed
        for _ in range(1 if loss.fixed else max_reweightings):
            d_new = objective.step(ev, e0, w, x, rcond)
            solves += 1
            if d_new is None:
                return _stop(state, loss, problem, SINGULAR, solves, linearization)
            change, d = float(np.max(np.abs(d_new - d))), d_new
            if loss.fixed:
                break
            w = loss.weight(e0 + apply_jacobian(problem.W, ev.G, ev.P, d))
            if change < tol:
                settled = True
                break
        size = float(np.max(np.abs(d)))
        if size < tol:
            return _stop(state.retract(d), loss, problem, CONVERGED, solves, linearization)
        state, accepted = _descend(objective, loss, state, d, cost0)
        if not accepted:
            detail = f" (cost {cost0:.6g}, step {size:.3g})"
            return _stop(state, loss, problem, COULD_NOT_DECREASE, solves, linearization, detail)
        status = ITERATION_LIMIT if settled else REWEIGHTING_LIMIT
    return _stop(state, loss, problem, status, solves, max_linearizations, detail)


def _descend(objective: _Objective, loss: Loss, state: State, d: np.ndarray, cost0: float) -> tuple[State, bool]:
    """The state moved by ``d``, halved while that raises the cost; (state, whether a step was taken)."""
    problem = objective.problem
    for _ in range(MAX_HALVINGS + 1):
        trial = state.retract(d)
        e = problem.whiten(problem.evaluate(trial, want_jacobian=True).r)
        cost = objective.cost(loss, e, trial)
        if np.isfinite(cost) and cost <= cost0 + COST_INCREASE_TOL * max(abs(cost0), 1.0):
            return trial, True
        d = 0.5 * d
    return state, False


def _stop(state, loss: Loss, problem, status: int, solves: int, linearizations: int, detail: str = "") -> KernelResult:
    weights = loss.weight(problem.whitened(state))
    message = TERMINATION_MESSAGES[status] + detail
    return KernelResult(
        state, weights, Termination(status=status, message=message, solves=solves, linearizations=linearizations)
    )
