"""The leg-length factor: one GTSAM custom factor per measured sample, evaluated in batches.

A sample's factor connects one variable, the model's parameters in preconditioned
coordinates (and, for tracker-frame data, the registration poses). There are no
pose variables per sample, so the graph keeps one to a few variables whatever the
sample count: GTSAM's Python custom factors copy the Values on every call, and
each Jacobian block handed back costs a conversion (six 7-D leg variables cost
15 us a linearisation call at 5,000 samples, one 42-D variable ~4 us with its block Fortran-ordered).

The GTSAM variable is ``phi`` with ``theta = theta_0 + T phi``: ``theta_0`` the robust
stage's estimate, ``T`` (n_params, m) the inverse square root of the parameters'
information there on the directions the gauge and the model's ties leave free
(:meth:`factors.problem.core.CalibrationProblem.preconditioner`). The gauge and the
ties hold exactly, and in ``phi`` the parameters' information is about the identity,
so LM's damping treats every direction alike and its Cholesky sees a condition
number near 1 instead of ~1e8 (joints at z = 0) or ~1e24 (stiff tie rows).

Error (6,): ``e = M_n r_n`` with ``r_n`` the raw leg residuals of the problem
and ``M_n = diag(sqrt(w_n)) W_n`` (whitening and per-component robust weights).

Why batches: every GTSAM pass (an error evaluation, a linearisation) calls all N
factors at the same Values. The first call at a point evaluates the whole problem
vectorised (:class:`BatchEvaluator`) and every factor then returns its own rows,
so a pass costs one numpy evaluation plus N cheap callbacks (about 5 us a
linearisation call, 1.5 us an error call; ``subcal bench speed`` measures them)
instead of N small numpy evaluations.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from factors.problem.core import CalibrationProblem, State
from factors.problem.normal_equations import dense_jacobian
from kinematics.parameters import N_LEGS

PARAMETERS_KEY: int = gtsam.symbol("p", 0)
CHUNK = 4096  # samples per chunk of factor Jacobians (8 MB at 42 parameters)


class BatchEvaluator:
    """Vectorised residuals and factor Jacobians of a problem at the last Values seen.

    Attributes:
        problem: the calibration problem.
        T: (n_params, m) preconditioner, ``theta = origin + T phi``.
        origin: (n_params,) ``theta_0`` (zeros unless given).
        M: (N, 6, 6) ``diag(sqrt(w)) W`` the factors apply (set by :meth:`set_weights`).
    """

    def __init__(
        self,
        problem: CalibrationProblem,
        T: np.ndarray,
        weights: np.ndarray | None = None,
        origin: np.ndarray | None = None,
    ):
        self.problem = problem
        self.T = T
        self.origin = np.zeros(T.shape[0]) if origin is None else np.asarray(origin, dtype=float)
        self._T_pinv = np.linalg.pinv(T)
        self.M = problem.W.copy()
        if weights is not None:
            self.set_weights(weights)
        self._cache: tuple = ()

    def set_weights(self, weights: np.ndarray) -> None:
        """Per-component robust weights (N, 6) in [0, 1] for every factor; the whitening of the problem."""
        self.M = np.sqrt(weights)[:, :, None] * self.problem.W
        self._cache = ()

    def release(self) -> None:
        """Drop the cached evaluations (two points: ~0.1 GB at 100,000 samples) once solving is done."""
        self._cache = ()

    # --- conversions between States and GTSAM Values ---------------------------------
    def values(self, state: State) -> gtsam.Values:
        """GTSAM Values of ``state`` (parameters preconditioned; a theta off ``origin + range(T)`` is projected)."""
        values = gtsam.Values()
        values.insert(PARAMETERS_KEY, self._T_pinv @ (state.theta - self.origin))
        for key, pose in zip(self.problem.pose_keys, state.poses, strict=True):
            values.insert(key, pose)
        return values

    def state(self, values: gtsam.Values) -> State:
        """The State of GTSAM Values."""
        theta = self.origin + self.T @ values.atVector(PARAMETERS_KEY)
        return State(theta, tuple(values.atPose3(k) for k in self.problem.pose_keys))

    @property
    def keys(self) -> list[int]:
        """Every variable of the graph: the parameters, then the registration poses (the covariance's order)."""
        return [PARAMETERS_KEY, *self.problem.pose_keys]

    def covariance_of_state(self, covariance_phi: np.ndarray) -> np.ndarray:
        """(n_u, n_u) covariance of the unknowns [theta, tangents] from that of the GTSAM variables."""
        n, m = self.T.shape
        T = np.zeros((n + covariance_phi.shape[0] - m, covariance_phi.shape[0]))
        T[:n, :m] = self.T
        T[n:, m:] = np.eye(covariance_phi.shape[0] - m)
        return T @ covariance_phi @ T.T

    # --- one evaluation per point ---------------------------------------------------------
    def _entry(self, values: gtsam.Values) -> dict:
        """The evaluation at ``values``: the exact bytes of every variable identify the point (a hit must be the
        very same point), one ``atVector`` and a comparison per call (~0.6 us); the last two points are kept, as
        LM's accepted point survives its last trial step."""
        key = values.atVector(PARAMETERS_KEY).tobytes()
        if self.problem.pose_keys:
            key += b"".join(values.atPose3(k).matrix().tobytes() for k in self.problem.pose_keys)
        for k, entry in self._cache:
            if k == key:
                return entry
        ev = self.problem.evaluate(self.state(values), want_jacobian=True)
        entry = {"e": (self.M @ ev.r[:, :, None])[:, :, 0], "ev": ev}
        self._cache = ((key, entry), *self._cache[:1])
        return entry

    def _blocks(self, entry: dict, n: int) -> tuple[int, np.ndarray, tuple[np.ndarray, ...]]:
        """(first sample, (c, m, 6) parameter blocks, per pose (c, 6, 6) blocks) of the chunk of ``CHUNK`` samples
        holding sample ``n``, computed when a pass enters it: GTSAM copies every block into its own linear
        factor, so the whole (N, m, 6) array beside those copies would double the peak (~0.2 GB at 100,000
        samples). Stored transposed: each factor's block is Fortran-ordered and reaches Eigen by one copy
        (6.5 -> 4.0 us a call)."""
        chunk = entry.get("chunk")
        if chunk is not None and chunk[0] <= n < chunk[0] + chunk[1].shape[0]:
            return chunk
        ev, (n_params, m) = entry["ev"], self.T.shape
        start = n - n % CHUNK
        rows = slice(start, min(start + CHUNK, ev.G.shape[0]))
        # the chunk's whitened Jacobian rows (M_n blockdiag(G_n)) times T: one matrix product
        MG = dense_jacobian(self.M[rows], ev.G[rows], None).reshape(-1, n_params)
        J = np.ascontiguousarray(np.swapaxes((MG @ self.T).reshape(-1, N_LEGS, m), 1, 2))
        MP = np.zeros((0, 0, 0)) if ev.P is None else self.M[rows] @ ev.P[rows]  # (c, 6, 6 per pose)
        poses = tuple(
            np.ascontiguousarray(np.swapaxes(MP[:, :, 6 * j : 6 * j + 6], 1, 2)) for j in range(MP.shape[2] // 6)
        )
        entry["chunk"] = (start, J, poses)
        return entry["chunk"]

    def error(self, n: int, this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        """Factor n's error (6,) at ``values``, and its Jacobians written into ``H`` when asked (GTSAM's
        ``CustomFactor`` callback, bound to ``n`` by ``functools.partial``)."""
        entry = self._entry(values)
        if H is not None:
            start, J, poses = self._blocks(entry, n)
            H[0] = J[n - start].T
            for j, block in enumerate(poses):
                H[1 + j] = block[n - start].T
        return entry["e"][n]


def leg_length_factor(evaluator: BatchEvaluator, n: int, noise_model: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """The 6-D custom factor of sample ``n`` on the parameters (and the registration poses).

    Args:
        evaluator: the batch evaluator the factor reads its rows from.
        n: sample index.
        noise_model: 6-D model applied to ``M_n r_n`` (Unit, or Robust(Huber, Unit)).
    """
    return gtsam.CustomFactor(noise_model, evaluator.keys, partial(evaluator.error, n))


def _linear_error(C: np.ndarray, c: np.ndarray, this, values: gtsam.Values, H) -> np.ndarray:
    if H is not None:
        H[0] = C
    return C @ values.atVector(PARAMETERS_KEY) - c


def build_graph(
    evaluator: BatchEvaluator, noise_model: gtsam.noiseModel.Base | None = None
) -> gtsam.NonlinearFactorGraph:
    """The factor graph of a problem: one factor per sample, and the priors.

    The priors are linear in ``phi``: ``diag(1/sigma) (origin + T phi - m)`` on the parameters with a prior.
    The gauge and tie rows need no factor: ``T`` spans only the directions they leave free.

    Args:
        evaluator: batch evaluator of the problem (its weights are read at every call).
        noise_model: per-sample 6-D noise model on the whitened error; Unit by default.
    """
    problem, T = evaluator.problem, evaluator.T
    model = noise_model if noise_model is not None else gtsam.noiseModel.Unit.Create(N_LEGS)
    graph = gtsam.NonlinearFactorGraph()
    for n in range(problem.n_samples):
        graph.add(leg_length_factor(evaluator, n, model))
    if problem.prior_sigmas is not None and np.any(np.isfinite(problem.prior_sigmas)):
        rows = np.flatnonzero(np.isfinite(problem.prior_sigmas))
        scale = 1.0 / problem.prior_sigmas[rows]
        C, c = scale[:, None] * T[rows], scale * (problem.prior_mean - evaluator.origin)[rows]
        unit = gtsam.noiseModel.Unit.Create(rows.size)
        graph.add(gtsam.CustomFactor(unit, [PARAMETERS_KEY], partial(_linear_error, C, c)))
    return graph
