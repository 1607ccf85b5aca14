"""The graph builder for a session: base-frame or tracker-frame problem, its parameter layout and priors."""

from __future__ import annotations

from collections.abc import Sequence

from factors.options import CalibrationOptions
from factors.problem.base_frame import BaseFrameProblem
from factors.problem.core import CalibrationProblem
from factors.problem.priors import prior_mean_for, prior_sigmas_for
from factors.problem.tracker_frame import TrackerFrameProblem
from factors.terms.fit import reference_conditions
from kinematics.errors import InputError
from kinematics.leg_terms import stroke_range
from kinematics.parameters import ParameterLayout
from kinematics.session import Session


def build_problem(
    session: Session, options: CalibrationOptions, terms: Sequence[str] | None = None
) -> CalibrationProblem:
    """The graph builder's problem for ``session`` (base or tracker frame) under ``options``.

    ``terms``: the terms to model (default ``options.terms``; the pitch term at ``options.pitch_lead_mm``, the
    stroke term over the declared stroke or the commanded range).
    """
    terms = options.requested_terms if terms is None else terms
    if "pitch" in terms and options.pitch_lead_mm is None:
        raise InputError("options.pitch_lead_mm", "the pitch term needs the lead screws' lead (mm, e.g. 5)")
    # the stroke term curves over the declared stroke, else over the legs this calibration commanded
    stroke = stroke_range(session.geometry.stroke_mm, session.leg_lengths) if "stroke" in terms else None
    # the stroke term's spline part comes with its two priors (declared, or chosen: factors.terms.smoothness)
    priors = options.priors
    knots = priors is not None and None not in (priors.stroke_bend_mm, priors.stroke_smoothness_mm)
    layout = ParameterLayout.for_terms(options.scale_factors, terms, options.pitch_lead_mm, stroke, knots)
    priors = prior_sigmas_for(layout, options)
    reference = reference_conditions(session, options) if layout.terms else None
    kwargs = {"prior_mean": prior_mean_for(layout, options), "reference": reference}
    if session.frame == "tracker":
        return TrackerFrameProblem(session, layout, priors, shared_registration=options.share_base_T_tracker, **kwargs)
    return BaseFrameProblem(session, layout, priors, **kwargs)
