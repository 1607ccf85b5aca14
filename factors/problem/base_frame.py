"""Graph builder for poses measured in the base frame (``"frame": "base"``).

Sample n: commanded legs ``l_n`` and the measured ``base_T_platform`` pose
``q_n``. The residual ``r_n = l_n - l_model(q_n; theta)`` is
:func:`kinematics.leg_residual.leg_residual_and_jacobian` with the constants of
each sample precomputed once. The whitening uses ``J_q = dl/dq`` at the nominal
and the measured pose (:mod:`kinematics.leg_noise`): parameters of ~1 mm change
it by ~0.2 %, so it is not re-evaluated during the solve.
"""

from __future__ import annotations

import numpy as np

from factors.problem.core import CalibrationProblem, Evaluation, State
from kinematics.jacobians import dl_dq
from kinematics.leg_residual import SampleArrays
from kinematics.parameters import ParameterLayout
from kinematics.session import Session


class BaseFrameProblem(CalibrationProblem):
    """Leg-length residuals of base-frame samples as a function of the parameters only."""

    frame = "base"

    def __init__(self, session: Session, layout: ParameterLayout, prior_sigmas: np.ndarray | None, **kwargs):
        super().__init__(session, layout, prior_sigmas, **kwargs)
        self.arrays = SampleArrays.build(session.geometry, session.leg_lengths, session.poses)
        self.set_noise(session.noise, self.initial_state())

    def _evaluate(self, state: State, want_jacobian: bool = True) -> Evaluation:
        """Residuals (N, 6) mm and per-leg Jacobians (N, 6, k) at ``state.theta``."""
        r, G = self.residuals(self.arrays.R, self.arrays.offset_vectors, state.theta, want_jacobian)
        return Evaluation(r, G, None)

    def measurement_jacobian(self, state: State) -> np.ndarray:
        """(N, 6, 6) ``dl/dq`` of the nominal at the measured poses (mm/mm, mm/rad); the same at every state."""
        if getattr(self, "_J", None) is None:
            self._J = dl_dq(self.nominal, self.session.poses)
        return self._J
