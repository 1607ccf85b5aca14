"""The leg-length factor: one GTSAM custom factor per measured sample, evaluated in batches.

A sample's factor connects the six per-leg parameter variables (and, for
tracker-frame data, the registration poses). There are no pose variables per
sample, so the graph keeps a handful of variables whatever the sample count:
GTSAM's Python custom factors copy the Values on every call.

The GTSAM leg variables are the per-leg parameters in preconditioned
coordinates, ``theta_i = T_i phi_i`` (see
:meth:`factors.problem.core.CalibrationProblem.preconditioners`).

Error (6,): ``e = M_n r_n`` with ``r_n`` the raw leg residuals of the problem
and ``M_n = diag(sqrt(w_n)) W_n`` (whitening and per-component robust weights).

Why batches: every GTSAM pass (an error evaluation, a linearisation, the
marginals) calls all N factors at the same Values. The first call of a pass
evaluates the whole problem vectorised (:class:`BatchEvaluator`) and every
factor then returns its own rows, so a pass costs one numpy evaluation plus
N cheap callbacks instead of N small numpy evaluations.
"""

from __future__ import annotations

import threading
from functools import partial

import gtsam
import numpy as np

from factors.problem.core import CalibrationProblem, State
from kinematics.parameters import N_LEGS

LEG_KEYS: tuple[int, ...] = tuple(gtsam.symbol("l", i) for i in range(N_LEGS))


class BatchEvaluator:
    """Vectorised residuals and factor Jacobians of a problem at the last Values seen.

    Attributes:
        problem: the calibration problem.
        T: (6, k, k) preconditioners of the leg variables.
        M: (N, 6, 6) ``diag(sqrt(w)) W`` the factors apply (set by :meth:`set_weights`).
    """

    def __init__(self, problem: CalibrationProblem, T: np.ndarray, weights: np.ndarray | None = None):
        self.problem = problem
        self.T = T
        self.M = problem.W.copy()
        if weights is not None:
            self.set_weights(weights)
        self._lock = threading.Lock()
        self._cache: tuple | None = None
        self._pass: tuple[dict, int] | None = None  # (the entry of the pass under way, the next factor expected)

    def set_weights(self, weights: np.ndarray) -> None:
        """Per-component robust weights (N, 6) in [0, 1] for every factor; the whitening of the problem."""
        self.M = np.sqrt(weights)[:, :, None] * self.problem.W
        self._cache = self._pass = None

    # --- conversions between States and GTSAM Values ---------------------------------
    def values(self, state: State) -> gtsam.Values:
        """GTSAM Values of ``state`` (leg variables preconditioned)."""
        values = gtsam.Values()
        blocks = self.problem.layout.blocks(state.theta)
        for key, T_i, block in zip(LEG_KEYS, self.T, blocks, strict=True):
            values.insert(key, np.linalg.solve(T_i, block))
        for key, pose in zip(self.problem.pose_keys, state.poses, strict=True):
            values.insert(key, pose)
        return values

    def state(self, values: gtsam.Values) -> State:
        """The State of GTSAM Values."""
        phi = np.stack([values.atVector(k) for k in LEG_KEYS])
        theta = np.einsum("ijk,ik->ij", self.T, phi).reshape(-1)
        return State(theta, tuple(values.atPose3(k) for k in self.problem.pose_keys))

    def covariance_of_state(self, covariance_phi: np.ndarray) -> np.ndarray:
        """(n_u, n_u) covariance of the unknowns [theta, tangents] from that of the GTSAM variables."""
        k = self.problem.layout.per_leg
        T = np.eye(covariance_phi.shape[0])
        for i in range(N_LEGS):
            T[k * i : k * (i + 1), k * i : k * (i + 1)] = self.T[i]
        return T @ covariance_phi @ T.T

    # --- the batch cache ----------------------------------------------------------------
    def _key(self, values: gtsam.Values) -> bytes:
        # the exact bytes of every variable: a cache hit must be the very same point
        parts = [values.atVector(k).tobytes() for k in LEG_KEYS]
        parts += [values.atPose3(k).matrix().tobytes() for k in self.problem.pose_keys]
        return b"".join(parts)

    def _entry(self, n: int, values: gtsam.Values) -> dict:
        """The evaluation factor ``n`` reads. GTSAM's passes (an error, a linearisation) call the factors in order
        0..N-1 at one Values: the point is identified (its exact bytes) once per pass, at factor 0, and the
        others of the pass read the same entry (building the key on every call cost 0.77 s of 1.4 s in 55,000
        calls at 5,000 samples). A call out of that order is looked up by its own key."""
        if n == 0:
            entry = self._lookup(values)
            self._pass = (entry, 1)
            return entry
        current = self._pass
        if current is not None and current[1] == n:
            self._pass = (current[0], n + 1)
            return current[0]
        return self._lookup(values)

    def _lookup(self, values: gtsam.Values) -> dict:
        key = self._key(values)
        cache = self._cache  # the last two points: LM's accepted point survives its last trial step
        if cache is not None:
            for k, entry in cache:
                if k == key:
                    return entry
        with self._lock:
            for k, entry in self._cache or ():
                if k == key:
                    return entry
            state = self.state(values)
            ev = self.problem.evaluate(state, want_jacobian=True)
            entry = {"e": (self.M @ ev.r[:, :, None])[:, :, 0], "ev": ev}
            self._cache = ((key, entry), *(self._cache or ())[:1])
            return entry

    def _blocks(self, entry: dict) -> tuple[np.ndarray, np.ndarray | None]:
        # computed once per state, on the first linearisation at it
        if "legs" not in entry:
            ev = entry["ev"]
            GT = np.einsum("nia,iab->nib", ev.G, self.T)
            # (N, 6 legs, 6 rows, k): each factor's block for leg i is contiguous
            entry["legs"] = np.ascontiguousarray(np.swapaxes(self.M, 1, 2)[:, :, :, None] * GT[:, :, None, :])
            entry["poses"] = None if ev.P is None else self.M @ ev.P  # (N, 6, p)
        return entry["legs"], entry["poses"]

    def error(self, n: int, values: gtsam.Values, H: list | None) -> np.ndarray:
        """Factor n's error (6,) at ``values``, and its Jacobians written into ``H`` when asked."""
        entry = self._entry(n, values)
        if H is not None:
            legs, poses = self._blocks(entry)
            mine = legs[n]
            for i in range(N_LEGS):
                H[i] = mine[i]
            for j in range(len(self.problem.pose_keys)):
                H[N_LEGS + j] = poses[n, :, 6 * j : 6 * j + 6]
        return entry["e"][n]


def _factor_error(evaluator: BatchEvaluator, n: int, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
    return evaluator.error(n, values, H)


def leg_length_factor(evaluator: BatchEvaluator, n: int, noise_model: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """The 6-D custom factor of sample ``n`` on the leg variables (and the registration poses).

    Args:
        evaluator: the batch evaluator the factor reads its rows from.
        n: sample index.
        noise_model: 6-D model applied to ``M_n r_n`` (Unit, or Robust(Huber, Unit)).
    """
    keys = [*LEG_KEYS, *evaluator.problem.pose_keys]
    return gtsam.CustomFactor(noise_model, keys, partial(_factor_error, evaluator, n))


def _gauge_error(C: np.ndarray, T: np.ndarray, this, values: gtsam.Values, H) -> np.ndarray:
    phi = np.stack([values.atVector(k) for k in LEG_KEYS])
    theta = np.einsum("ijk,ik->ij", T, phi).reshape(-1)
    if H is not None:
        k = T.shape[1]
        for i in range(N_LEGS):
            H[i] = C[:, k * i : k * (i + 1)] @ T[i]
    return C @ theta


def _linear_prior_error(C: np.ndarray, mean: np.ndarray, this, values: gtsam.Values, H) -> np.ndarray:
    phi = values.atVector(this.keys()[0])
    if H is not None:
        H[0] = C
    return C @ (phi - mean)


def build_graph(
    evaluator: BatchEvaluator, noise_model: gtsam.noiseModel.Base | None = None
) -> gtsam.NonlinearFactorGraph:
    """The factor graph of a problem: one factor per sample, the priors, and the gauge (if any).

    Args:
        evaluator: batch evaluator of the problem (its weights are read at every call).
        noise_model: per-sample 6-D noise model on the whitened error; Unit by default.
    """
    problem = evaluator.problem
    model = noise_model if noise_model is not None else gtsam.noiseModel.Unit.Create(N_LEGS)
    graph = gtsam.NonlinearFactorGraph()
    for n in range(problem.n_samples):
        graph.add(leg_length_factor(evaluator, n, model))
    if problem.prior_sigmas is not None:
        k = problem.layout.per_leg
        sigmas = problem.prior_sigmas.reshape(N_LEGS, k)
        means = problem.prior_mean.reshape(N_LEGS, k)
        for key, T_i, sigma, mean in zip(LEG_KEYS, evaluator.T, sigmas, means, strict=True):
            phi_mean = np.linalg.solve(T_i, mean)
            if np.all(np.isfinite(sigma)):
                # theta_i ~ N(m, D^-1) is phi_i ~ N(T_i^-1 m, (T_i^T D T_i)^-1)
                information = T_i.T @ np.diag(1.0 / sigma**2) @ T_i
                graph.add(gtsam.PriorFactorVector(key, phi_mean, gtsam.noiseModel.Gaussian.Information(information)))
            elif np.any(np.isfinite(sigma)):  # only some parameters of this leg have a prior
                rows = np.flatnonzero(np.isfinite(sigma))
                C = np.diag(1.0 / sigma[rows]) @ np.eye(k)[rows] @ T_i
                unit = gtsam.noiseModel.Unit.Create(rows.size)
                graph.add(gtsam.CustomFactor(unit, [key], partial(_linear_prior_error, C, phi_mean)))
    C = problem.gauge_matrix()
    if C is not None:
        sigma = gtsam.noiseModel.Isotropic.Sigma(C.shape[0], problem.gauge_sigma)
        graph.add(gtsam.CustomFactor(sigma, list(LEG_KEYS), partial(_gauge_error, C, evaluator.T)))
    return graph
