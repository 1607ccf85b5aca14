"""The graph builder for a session: base-frame or tracker-frame problem, its parameter layout and priors."""

from __future__ import annotations

from collections.abc import Sequence

from factors.options import CalibrationOptions
from factors.problem.base_frame import BaseFrameProblem
from factors.problem.core import CalibrationProblem
from factors.problem.priors import prior_mean_for, prior_sigmas_for
from factors.problem.tracker_frame import TrackerFrameProblem
from factors.terms.fit import reference_conditions
from kinematics.parameters import ParameterLayout
from kinematics.session import Session


def build_problem(
    session: Session, options: CalibrationOptions, terms: Sequence[str] | None = None
) -> CalibrationProblem:
    """The graph builder's problem for ``session`` (base or tracker frame) under ``options``.

    ``terms``: the condition terms to model (default ``options.terms``).
    """
    layout = ParameterLayout.for_terms(options.scale_factors, options.requested_terms if terms is None else terms)
    priors = prior_sigmas_for(layout, options)
    reference = reference_conditions(session, options) if layout.terms else None
    kwargs = {"prior_mean": prior_mean_for(layout, options), "reference": reference}
    if session.frame == "tracker":
        return TrackerFrameProblem(session, layout, priors, shared_registration=options.share_base_T_tracker, **kwargs)
    return BaseFrameProblem(session, layout, priors, **kwargs)
