"""Use cases shared by the CLI and the REST service.

Each function takes parsed, typed input (geometries, sessions, results, arrays
in mm and deg as documented) and returns a typed result or a JSON-ready
document. Errors are :class:`kinematics.errors.InputError` naming the field;
the front ends only translate them (CLI: one line and exit code 2; REST: a
problem document with status 422).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.core.formats import design_document
from factors.options import CalibrationOptions
from factors.result.document import CalibrationResult
from factors.result.validation import Validation
from kinematics.conditions import ConditionTerms
from kinematics.errors import InputError
from kinematics.geometry import PRESETS, Geometry, Workspace
from kinematics.leg_terms import LegCorrection
from kinematics.rotations import poses_deg_to_rad, poses_rad_to_deg
from kinematics.session import Noise, Session


def presets() -> list[dict[str, Any]]:
    """Geometry presets with their workspaces (mm, deg)."""
    return [
        {
            "name": p.name,
            "description": p.description,
            "geometry": p.geometry.to_dict(),
            "workspace": p.workspace.to_dict(),
        }
        for p in PRESETS.values()
    ]


def inverse_kinematics(
    model: Geometry,
    poses_deg: np.ndarray,
    field: str = "poses",
    allow_outside_limits: bool = False,
    terms: ConditionTerms | None = None,
    conditions: np.ndarray | None = None,
    leg_terms: LegCorrection | None = None,
) -> dict[str, Any]:
    """``{"leg_lengths": [[6] ...]}`` (mm) that put ``model`` at poses (N, 6; mm, deg): commands for hardware.

    Poses outside the declared workspace and legs outside the declared stroke are refused, naming
    the pose, the axis or leg and the limit; without declared limits, clearly impossible requests
    (legs <= 0, a pose more than 1 m from home) are refused and the answer says no limits are set.
    ``allow_outside_limits`` skips the declared limits (for experts; logged). A model with
    condition ``terms`` commands at ``conditions`` ((2,) [elevation deg, temperature C]), or at
    its reference conditions when none are given; the answer says which. A model with leg terms
    (``leg_terms``, :class:`kinematics.leg_terms.LegCorrection`: backlash, pitch, stroke) commands them, the
    backlash for the approach it names; the answer's ``leg_terms`` block says which.

    Raises:
        InputError: naming the pose (``poses[k]``), the leg or axis, and the limit.
    """
    from kinematics.inverse import leg_lengths_at
    from kinematics.limits import check_command, check_physical_poses

    poses = poses_deg_to_rad(poses_deg)
    check_physical_poses(model, poses, field)  # whatever the override: before anything is computed
    with np.errstate(all="ignore"):
        lengths = leg_lengths_at(model, poses, terms, conditions)
        if leg_terms is not None:
            lengths = leg_terms.commands(lengths, model.length_scales)
    check_command(model, poses, lengths, field, allow_outside_limits)
    return {
        "leg_lengths": lengths.tolist(),
        **_limits_note(model, allow_outside_limits),
        **_conditions_note(terms, conditions),
        **({"leg_terms": leg_terms.note()} if leg_terms is not None else {}),
    }


def forward_kinematics(
    model: Geometry,
    lengths_mm: np.ndarray,
    field: str = "leg_lengths",
    allow_outside_limits: bool = False,
    terms: ConditionTerms | None = None,
    conditions: np.ndarray | None = None,
    leg_terms: LegCorrection | None = None,
) -> dict[str, Any]:
    """``{"poses": [[6] | null ...], "converged": [...]}`` (mm, deg) the model reaches with the legs (N, 6; mm).

    Legs outside the declared stroke (or <= 0) are refused, and so are poses outside the declared
    workspace, unless ``allow_outside_limits``. Condition ``terms``, ``conditions`` and ``leg_terms`` (the legs
    sent in order under its approach): as :func:`inverse_kinematics`.

    Raises:
        InputError: naming the row, the leg or axis, and the limit.
    """
    from kinematics.forward import forward_kinematics as fk
    from kinematics.limits import check_command, check_leg_values, check_stroke

    check_leg_values(lengths_mm, field)  # whatever the override, before anything is computed
    if not allow_outside_limits:
        check_stroke(model, lengths_mm, field)  # the legs first: the poses' check needs the FK
    static = lengths_mm if leg_terms is None else leg_terms.static(lengths_mm, model.length_scales)
    if terms is not None:
        static = terms.static_from_commands(model, static, terms.broadcast(conditions, len(lengths_mm)))
    with np.errstate(all="ignore"):
        result = fk(model, static)
    reached = np.where(result.converged[:, None], result.poses, model.home_pose)
    check_command(model, reached, lengths_mm, field, allow_outside_limits)
    poses = poses_rad_to_deg(result.poses)
    return {
        "poses": [p.tolist() if ok else None for p, ok in zip(poses, result.converged, strict=True)],
        "converged": result.converged.tolist(),
        **_limits_note(model, allow_outside_limits),
        **_conditions_note(terms, conditions),
        **({"leg_terms": leg_terms.note()} if leg_terms is not None else {}),
    }


def _conditions_note(terms: ConditionTerms | None, conditions: np.ndarray | None) -> dict[str, Any]:
    """The answer's ``conditions`` block: which conditions the commands are for, and how they were found."""
    from kinematics.conditions import conditions_to_dict

    if terms is None:
        if conditions is None:
            return {}
        return {
            "conditions": {
                **conditions_to_dict(conditions),
                "note": "the model has no condition terms: the commands do not depend on the conditions",
            }
        }
    used = terms.reference if conditions is None else np.asarray(conditions, dtype=float)
    if conditions is None:
        note = "no conditions given: commanded at the model's reference conditions"
    elif terms.extrapolated(used):
        note = "outside the calibrated range of conditions: the condition terms are extrapolated"
    else:
        note = "commanded at the given conditions"
    if not terms.terms:
        note += " (the calibration's tests dropped every condition term)"
    return {"conditions": {**conditions_to_dict(used), "terms": list(terms.terms), "note": note}}


def _limits_note(model: Geometry, allowed: bool) -> dict[str, Any]:
    if allowed:
        return {"limits": "not checked (allow_outside_limits)"}
    if model.stroke_mm is None and model.workspace is None:
        return {"limits": "none declared for this actuator: only impossible requests were refused"}
    return {"limits": "checked against the declared stroke and workspace"}


def design(
    geometry: Geometry,
    workspace: Workspace,
    noise: Noise,
    samples: int,
    scale: float = 1.0,
    criterion: str = "d-optimal",
    candidates: int = 2000,
    stroke_mm: tuple[float, float] | None = None,
    seed: int = 0,
    time_budget_s: float | None = None,
    plan: dict[str, Any] | None = None,
    approach: str = "as-designed",
    leg_terms: tuple[str, ...] = (),
) -> dict[str, Any]:
    """A designed pose set (the document ``subcal ik --poses`` reads); see :func:`kinematics.design.design_poses`.

    With a condition ``plan`` (:func:`kinematics.condition_plan.condition_plan`) whose terms depend on the pose
    (``gravity-statics``, ``thermal-plates``) the poses are chosen for the full model measured at the plan's
    calibration conditions, and the document says how well each term is then determined. ``approach``:
    ``"both-sides"`` measures each designed pose from below and from above
    (:func:`kinematics.leg_space_design.both_sides`); the document gives each leg-space term's predicted sigma
    for the poses in the order listed, beside a Latin hypercube's of as many samples; ``leg_terms`` (``pitch``,
    ``stroke``, ``scale``) are designed for with the parameters (``stroke`` spreads the legs over their stroke).

    Raises:
        InputError: naming the argument that makes the design impossible.
    """
    from kinematics.design import design_poses
    from kinematics.leg_space_design import stroke_with_room, with_room

    if approach == "both-sides":  # room for the moves about each pose, inside the stroke and the workspace
        stroke_mm = stroke_with_room(geometry, stroke_mm)
    try:
        d = design_poses(
            geometry,
            with_room(workspace) if approach == "both-sides" else workspace,
            noise,
            samples,
            scale=scale,
            criterion=criterion,
            n_candidates=candidates,
            stroke_mm=stroke_mm,
            seed=seed,
            time_budget_s=time_budget_s,
            leg_terms=tuple(leg_terms),
            **_plan_design(plan),
        )
    except InputError:
        raise
    except ValueError as exc:  # the design names its own arguments; the front ends name theirs
        field, _, message = str(exc).partition(": ")
        raise InputError({"n_samples": "samples", "n_candidates": "candidates"}.get(field, field), message) from None
    return {**design_document(d), **_leg_space_plan(geometry, workspace, noise, d.poses, approach)}


def _leg_space_plan(geometry: Geometry, workspace: Workspace, noise: Noise, poses, approach: str) -> dict[str, Any]:
    """The design's measuring sequence (``approach``) and each leg-space term's predicted sigma with it and with a
    Latin hypercube of as many samples (:mod:`kinematics.leg_space_design`)."""
    from kinematics.design import candidate_poses, inside_limits
    from kinematics.leg_space_design import APPROACH_OFFSET_MM, TERM_UNITS, both_sides, leg_term_sigmas
    from kinematics.limits import leg_limits
    from kinematics.rotations import poses_rad_to_deg

    if approach not in APPROACHES:
        raise InputError("approach", f"expected one of {', '.join(APPROACHES)}, got {approach!r}")
    sequence = both_sides(geometry, poses) if approach == "both-sides" else poses
    outside = np.flatnonzero(~inside_limits(geometry, sequence, *leg_limits(geometry, None)))
    if outside.size:
        raise InputError(
            "approach",
            f"poses[{outside[0]}] leaves the declared stroke or workspace when each pose is approached from both "
            f"sides ({APPROACH_OFFSET_MM:g} mm moves in z): use a smaller scale",
        )
    lhs = candidate_poses(geometry, workspace, len(sequence), 1.0, None, 1)
    sigmas = {**leg_term_sigmas(geometry, sequence, noise), "latin_hypercube": leg_term_sigmas(geometry, lhs, noise)}
    return {"poses": poses_rad_to_deg(sequence).tolist(), "approach": approach, "leg_term_sigmas": sigmas,
            "leg_term_units": TERM_UNITS}  # fmt: skip


APPROACHES = ("as-designed", "both-sides")


def _plan_design(plan: dict[str, Any] | None) -> dict[str, Any]:
    """design_poses' ``layout`` and ``conditions`` for a plan with pose-dependent terms (else nothing)."""
    from kinematics.parameters import ParameterLayout

    if plan is None:
        return {}
    layout = ParameterLayout.for_terms(False, plan["terms"])
    if not layout.pose_dependent:
        return {}
    conditions = np.array([[c["elevation_deg"], c["temperature_c"]] for c in plan["calibration"]])
    return {"layout": layout, "conditions": conditions}


def check_session(session: Session) -> list[str]:
    """The input checks a calibration runs first, without solving: warnings, or InputError naming field and sample.

    Run at upload, so that a session that cannot calibrate is refused before it is stored.
    """
    from factors.solve.checks import check_input
    from factors.solve.pipeline import build_problem

    return check_input(build_problem(session, CalibrationOptions()))


def check_sessions(documents: list[dict | str], options: CalibrationOptions) -> list[str]:
    """Whether stored Session documents (or their JSON texts) can be calibrated together with ``options``,
    without solving.

    Frames and geometries must agree and the requested condition terms must be identifiable
    from the sessions' conditions; returns the warnings (e.g. nearly collinear conditions).

    Raises:
        InputError: naming ``sessions[k]`` or ``options.terms``.
    """
    import json

    from factors.terms.fit import check_terms
    from kinematics.campaign import combine_sessions

    sessions = [Session.from_dict(json.loads(doc) if isinstance(doc, str) else doc) for doc in documents]
    return check_terms(combine_sessions(sessions), options.requested_terms)  # "auto" tries what is identifiable


def calibrate(session: Session | list[Session], options: CalibrationOptions | None = None) -> CalibrationResult:
    """Calibrate a session, or several sessions of one actuator together (:func:`factors.solve.pipeline.calibrate`)."""
    from factors.solve.pipeline import calibrate as solve

    return solve(session, options)


def validate(
    result: CalibrationResult,
    session: Session,
    truth: Geometry | None = None,
    truth_terms: ConditionTerms | None = None,
    allow_in_sample: bool = False,
    field: str = "session",
) -> Validation:
    """Accuracy of a result's model on held-out samples (tracker-frame ones through its registration).

    With conditions on the session, the model commands at them (its condition terms applied) and
    the truth, when given, reacts with ``truth_terms``. Samples the calibration used are refused
    (InputError naming ``field``) unless ``allow_in_sample``; the validation then says ``in_sample``.
    Its ``evidence`` tests the result's predicted accuracy on these samples with the noise the calibration used.
    """
    from dataclasses import replace

    from factors.result.validation import check_held_out, validate_model

    in_sample = check_held_out(result, session, allow_in_sample, field)
    terms = result.condition_terms
    noise, noise_dof = session.noise, None
    if result.noise is not None:
        noise = result.noise.estimated
        if result.noise.learned:  # the redundancy of the learned groups: how well the noise is known
            noise_dof = sum(r for g, r in result.noise.redundancy.items() if g not in result.noise.fixed) or None
    acc = result.accuracy
    predicted = (None, None) if acc is None else (acc.predicted_position_mm, acc.predicted_orientation_deg)
    v = validate_model(
        result.model,
        result.nominal,
        session,
        truth,
        result.registration,
        terms,
        truth_terms,
        noise,
        predicted,
        noise_dof,
        leg_terms=result.leg_correction(),
    )
    return replace(v, in_sample=in_sample)


def drift(
    a: CalibrationResult, b: CalibrationResult, threshold_mm: float | None = None, threshold_deg: float | None = None
) -> dict[str, Any]:
    """The drift document from calibration ``a`` to ``b`` (:func:`factors.drift.compare.compare`).

    ``threshold_mm``, ``threshold_deg``: practical thresholds on the mean command change (default: the
    larger predicted command error of the two calibrations).
    """
    from factors.drift.compare import compare

    return compare(a, b, threshold_mm, threshold_deg).to_dict()


def report_html(
    result: CalibrationResult, previous: CalibrationResult | None = None, context: dict | None = None
) -> str:
    """The self-contained HTML report of a result (with a drift section against ``previous``).

    ``context``: ``{"actuator", "session", "date", "metadata"}`` for the report's first lines.
    """
    from app.web.report import ReportContext, render_report

    return render_report(result, previous, ReportContext(**(context or {})))


def reregister(result: CalibrationResult, session: Session, estimate_target: bool = False):
    """Where the tracker stood for a new tracker-frame session, the model fixed.

    See :func:`factors.result.registration.reregister`.
    """
    from factors.result.registration import reregister as solve

    return solve(result, session, estimate_target)


def reregistered(result: CalibrationResult, session: Session, fit=None, estimate_target: bool = False):
    """The result with its registration replaced by the one of ``session`` (model and covariance unchanged).

    ``fit``: the :class:`factors.result.registration.Reregistration` already solved for ``session`` (solved here
    when None: each re-registration is solved once).
    """
    from dataclasses import replace

    fit = fit if fit is not None else reregister(result, session, estimate_target)
    warnings = [*result.warnings, *fit.warnings, fit.note(session.n_samples)]
    return replace(result, registration=fit.registration, warnings=warnings)
