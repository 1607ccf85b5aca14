"""The estimate of a live campaign after each measurement (docs/live-campaign.md, "The estimate").

A campaign's update must answer while the operator waits at the telescope, so it does
not run the batch pipeline (robust stages, GTSAM LM, marginals, adequacy checks: ~50-100 ms
at 100 poses). It solves the same problem (:func:`factors.solve.pipeline.build_problem`) with the
one Gauss-Newton kernel (:func:`factors.solve.gauss_newton.solve`), started from the previous
measurement's solution: a new pose moves the estimate by a fraction of its uncertainty,
so one or two relinearisations of all samples converge (cheaper at these sizes than the
book-keeping of incremental normal equations, and never stale). GTSAM's ISAM2 would
re-evaluate every Python ``CustomFactor`` per update all the same.

Spoiled readings are found by the deletion statistic of each sample,

    t_n = e_n^T (I - h_n)^-1 e_n / s   (kept),   t_n = e_n^T (I + h_n)^-1 e_n / s   (set aside),

``e_n`` (6,) its whitened residual, ``h_n = A_n H^-1 A_n^T`` its leverage and ``s`` a robust
variance factor (the median of the numerators over the median of chi-square(6)): chi-square
with 6 degrees of freedom on clean data whatever the leverage, so a new pose is judged by
what the others predict of it, and spoiled readings do not inflate the yardstick. The
covariance uses ``s2``, the variance factor of the kept samples. Beyond
the product's outlier threshold (``OUTLIER_NORM_6D ** 2``, the 99.9 % quantile) samples
are set aside, all of a round's at once (judged against the robust scale, so a few spoiled
readings do not hide each other), and taken back one at a time (the best first) when what
the others predict of them is within the threshold. The noise is learned as one
scale of the declared (``s2``) once the kept samples carry :data:`~factors.thresholds.MIN_REDUNDANT_OBSERVATIONS`
redundant observations; before that the declared noise stands and nothing is judged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factors.problem.core import CalibrationProblem, State
from factors.problem.normal_equations import dense_jacobian
from factors.solve.gauss_newton import Loss, Termination, solve
from factors.thresholds import MIN_REDUNDANT_OBSERVATIONS, NOISE_RATIO_RANGE, OUTLIER_NORM_6D
from kinematics.session import Noise

MAX_SET_ASIDE_ROUNDS = 8  # rounds of setting samples aside (all beyond the threshold) or taking one back, per update
CHI2_6_MEDIAN = 5.348120627447122  # scipy.stats.chi2.median(6)


@dataclass(frozen=True)
class LiveEstimate:
    """The campaign's estimate at its current samples.

    Attributes:
        problem: the problem solved (its layout, noise and samples).
        state: the solution.
        set_aside: (N,) bool, samples judged spoiled (not in the estimate).
        statistic: (N,) deletion statistic ``t_n`` (chi-square, 6 dof on clean data; NaN before the noise is
            learned).
        variance_factor: ``s2``, the learned noise over the declared squared (1 before it is learned).
        robust_variance_factor: ``s``, the robust one the statistics are judged against.
        redundancy: kept observations less the effective number of unknowns (``6 N_kept - tr(hat)``).
        noise_learned: whether ``s2`` is from the data.
        data_information: (n_u, n_u) the kept samples' information at the learned noise (``(H - P) / s2``).
        termination: the kernel's last termination.
    """

    problem: CalibrationProblem
    state: State
    set_aside: np.ndarray
    statistic: np.ndarray
    variance_factor: float
    robust_variance_factor: float
    redundancy: float
    noise_learned: bool
    data_information: np.ndarray
    termination: Termination

    @property
    def covariance(self) -> np.ndarray:
        """(n_params, n_params) the parameters' covariance at the learned noise (mm^2): the data's information and
        the priors' (and gauge's) as declared."""
        problem = self.problem
        return np.linalg.inv(self.data_information + problem.prior_information)[: problem.n_params, : problem.n_params]

    def machine_share(self, model) -> tuple[float, float] | None:
        """(mean position mm, angle deg) the machine adds to every command when the declared noise is the
        instrument's trusted spec and the learned noise exceeds it (:mod:`factors.accuracy.repeatability`; ``model``
        the current estimate's geometry), else None. Base-frame campaigns only: a tracker-frame campaign's
        poses are the tracker's, and its finished calibration says what the machine adds."""
        from factors.accuracy.repeatability import machine_share, significant_excess

        session = self.problem.session
        if not session.noise.instrument_trusted or not self.noise_learned or self.problem.frame != "base":
            return None
        if not significant_excess(self.variance_factor, self.redundancy):
            return None
        sigmas = session.noise.pose_sigmas
        v_pos, v_ori = ((self.variance_factor - 1.0) * sigmas[k] ** 2 for k in (0, 3))
        poses = session.poses[~self.set_aside]
        _, position, orientation = machine_share(model, session.geometry, poses, v_pos, v_ori)
        return position, orientation

    def lacking(self, lead_mm: float | None = None) -> list[str]:
        """The effects the model lacks that the adequacy checks find at this estimate (the structure and leg-space
        tests of :mod:`factors.accuracy.adequacy`, one Bonferroni family; no cross-validation), in words; the
        pitch test at the declared lead ``lead_mm`` (mm), else over its grid."""
        from factors.accuracy.adequacy import flag
        from factors.accuracy.leg_space_tests import leg_space_tests
        from factors.accuracy.structure_tests import structure_tests
        from factors.problem.linearized import Linearized

        weights = np.repeat((~self.set_aside)[:, None], 6, axis=1).astype(float)
        lin = Linearized.at(self.problem, self.state, weights, self.variance_factor)
        found = [t for t in flag(structure_tests(lin) + leg_space_tests(lin, lead_mm)) if t.significant]
        return [t.effect + MODELLED_BY.get(t.name, "") for t in found]

    @property
    def noise(self) -> Noise:
        """The learned 1-sigma noise (the declared, scaled by ``sqrt(s2)``)."""
        declared, k = self.problem.session.noise, float(np.sqrt(self.variance_factor))
        return Noise.estimate(declared.position_mm * k, declared.orientation_deg * k, declared.leg_length_mm * k)


# the effects a term of the calibration models: the campaign's answer says which
MODELLED_BY = {
    "backlash": ' (the backlash term models it: calibrate the samples with terms ["backlash"])',
    "screw_pitch": ' (the pitch term models it: calibrate the samples with terms ["pitch"] and its lead)',
    "stroke_nonlinearity": ' (the stroke term models it: calibrate the samples with terms ["stroke"])',
}


def live_estimate(problem: CalibrationProblem, start: State | None = None) -> LiveEstimate:
    """Solve ``problem`` from ``start`` (default its initial state), setting spoiled samples aside.

    Args:
        problem: the campaign's samples as a calibration problem (its priors keep the first steps well-posed).
        start: the previous update's solution (same layout; registration poses in the tracker frame).

    Returns:
        A :class:`LiveEstimate`; its ``termination`` says whether the last solve converged.
    """
    initial = problem.initial_state()  # sets the whitening (tracker frame: at the hand-eye start)
    state = initial if start is None else State(np.asarray(start.theta, float), tuple(start.poses))
    problem.update_whitening(state)
    n = problem.n_samples
    set_aside = np.zeros(n, bool)
    for _ in range(MAX_SET_ASIDE_ROUNDS):
        weights = np.repeat((~set_aside).astype(float)[:, None], 6, axis=1)
        out = solve(problem, state, Loss("fixed", weights=weights), max_linearizations=8)
        state = out.state
        t, s2, robust, redundancy, H, learned = _deletion_statistics(problem, state, set_aside)
        worst_kept = np.where(set_aside, -np.inf, t)
        worst_aside = np.where(set_aside, t, np.inf)
        threshold = OUTLIER_NORM_6D**2
        if learned and worst_kept.max() > threshold:
            # every kept sample beyond the threshold at once (the yardstick is the robust scale): one per round left
            # spoiled readings in the estimate and its noise when a third of the samples were spoiled
            set_aside |= worst_kept > threshold
        elif learned and worst_aside.min() <= threshold:
            set_aside[int(np.argmin(worst_aside))] = False  # what the others predict of it is within the noise
        else:
            break
    return LiveEstimate(
        problem,
        state,
        set_aside,
        t,
        s2,
        robust,
        redundancy,
        learned,
        (H - problem.prior_information) / s2,
        out.termination,
    )


def _deletion_statistics(problem: CalibrationProblem, state: State, set_aside: np.ndarray):
    """((N,) t_n, s2, the robust variance factor, redundancy, (n_u, n_u) information H at the declared noise, noise
    learned) at ``state``."""
    kept = ~set_aside
    weights = np.repeat(kept.astype(float)[:, None], 6, axis=1)
    H, _, ev = problem.information(state, weights)
    Hinv = np.linalg.inv(H)
    A = dense_jacobian(problem.W, ev.G, ev.P)  # (N, 6, n_u)
    e = problem.whiten(ev.r)
    h = A @ Hinv @ np.swapaxes(A, 1, 2)  # (N, 6, 6) leverage
    redundancy = float(6 * kept.sum() - np.einsum("nkk->", h[kept]))
    learned = redundancy >= MIN_REDUNDANT_OBSERVATIONS
    low, high = NOISE_RATIO_RANGE  # as the batch calibration: beyond it the data say nothing sane about the noise
    s2 = float(np.clip(np.sum(e[kept] ** 2) / redundancy, low**2, high**2)) if learned else 1.0
    sign = np.where(kept, -1.0, 1.0)[:, None, None]
    M = np.eye(6)[None] + sign * h
    u = np.einsum("nk,nk->n", e, np.linalg.solve(M, e[:, :, None])[:, :, 0])  # s2 chi2(6) on clean data
    # judged against a robust scale: spoiled readings not yet set aside must not inflate the yardstick
    robust = float(np.clip(np.median(u) / CHI2_6_MEDIAN, low**2, high**2))
    t = u / robust
    return (t if learned else np.full(len(t), np.nan)), s2, (robust if learned else 1.0), redundancy, H, learned
