"""Leg-space structure tests: machine errors of the actuators that look like noise (docs/estimator.md, "Adequacy").

Score tests (:func:`factors.accuracy.structure_tests.score_test`) of leg-length effects of the
actuators themselves, as functions of each leg's commanded length ``l`` (mm) and of the order
the poses were commanded in, in the accuracy block's one test family:

- ``backlash``: per leg, ``b_i`` times the sign of the commanded change since the previous
  pose of the session (a lead screw's play: the length depends on the side it was approached
  from; the first pose of a session and unchanged legs count 0), tested given a per-leg linear
  and quadratic function of the length (the sign follows the length: a long leg was more likely
  reached from a shorter one, so a pose-dependent leg error would otherwise read as backlash);
- ``screw_pitch``: per leg, sine and cosine of ``2 pi l / lead`` (a lead screw's periodic
  error) at the declared lead (``options.pitch_lead_mm``), else for each lead of
  :data:`PITCH_LEADS_MM`: one test for the grid, its p-value the smallest lead's times the
  number of leads (Bonferroni within), the lead named;
- ``stroke_nonlinearity``: per leg, the centred square of ``l`` over the leg's commanded
  range and its cube less the cube's straight-line part (an encoder or screw nonlinearity over the
  stroke, a curve or an S-curve: the cube's own line is the scale test's, and without it an S-curve,
  orthogonal to the square, went unseen);
- ``encoder_scale``: per leg, ``l`` centred (an encoder scale error; not tested when the model has
  its scale factors, which absorb it: p ~ 1 on 400 ppm, a test that only costs the family a slot);
- ``legs_warming``: common to all legs, ``L_i = l_i + offset_i`` times the sample order within
  each session (the legs warming during a session: a length change in proportion to each leg's
  length). A common growth of the legs reads much like a pose drift (``sample_order_trend``), so
  each is also tested beyond the other (:func:`told_from_drift`): when a drift explains the data
  and the warming adds nothing to it, the warming test is not significant whatever its p-value
  (``explained_by``); its sentence says which of the two the data point to, or that the two cannot
  be told apart (``alike``: the prediction then counts the larger of their readings).

The leg with the largest estimated effect is named in the test's sentence.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from factors.accuracy.structure_tests import (
    StructureTest,
    conditional_columns,
    leg_columns,
    sample_order_trend,
    score_test,
)
from factors.problem.linearized import Linearized
from factors.thresholds import PITCH_LEADS_MM, TELL_APART_P
from kinematics.backlash import approach_signs as commanded_approach
from kinematics.campaign import session_slices
from kinematics.parameters import N_LEGS

LEG_EFFECTS = {
    "backlash": "leg lengths that depend on the side each leg was approached from (backlash of the actuators)",
    "screw_pitch": "a periodic leg-length error with the leg's length (a lead screw's pitch error)",
    "stroke_nonlinearity": "a leg-length error curving over each leg's stroke (an encoder or screw nonlinearity)",
    "encoder_scale": "a leg-length error in proportion to each leg's length (an encoder scale error)",
    "legs_warming": "leg lengths growing in proportion to their length through each session (the legs warming)",
}


def _per_leg(values: np.ndarray) -> np.ndarray:
    """(N, 6, 6 * q) leg-space columns: leg i's effect ``values[:, i, :]`` (N, 6, q) on leg i alone."""
    n, _, q = values.shape
    d = np.zeros((n, N_LEGS, N_LEGS * q))
    for i in range(N_LEGS):
        d[:, i, q * i : q * (i + 1)] = values[:, i, :]
    return d


def approach_signs(lin: Linearized) -> np.ndarray:
    """(N, 6) sign of each leg's commanded change since the previous pose of its session (0 at a session's start):
    the backlash term's approach directions (:func:`kinematics.backlash.approach_signs`)."""
    session = lin.problem.session
    return commanded_approach(session.leg_lengths, session_slices(session))


def _stroke_position(lin: Linearized) -> np.ndarray:
    """(N, 6) each leg's commanded length mapped to about -1..1 over its commanded range."""
    legs = lin.problem.session.leg_lengths
    low, high = legs.min(axis=0), legs.max(axis=0)
    return (legs - 0.5 * (low + high)) / np.maximum(0.5 * (high - low), 1.0)


def _beyond_line(u: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(N, 6) ``values`` (N, 6) less, per leg, their least-squares line in ``u`` (N, 6)."""
    out = np.empty_like(values)
    for i in range(u.shape[1]):
        X = np.stack([np.ones(u.shape[0]), u[:, i]], axis=1)
        out[:, i] = values[:, i] - X @ np.linalg.lstsq(X, values[:, i], rcond=None)[0]
    return out


def leg_space_effects(lin: Linearized) -> dict[str, np.ndarray]:
    """Leg-space columns (N, 6, q) mm of the effects other than the pitch (module docstring)."""
    problem = lin.problem
    u = _stroke_position(lin)
    square = u**2 - np.mean(u**2, axis=0)
    out = {
        "backlash": _per_leg(approach_signs(lin)[:, :, None]),
        "stroke_nonlinearity": _per_leg(np.stack([square, _beyond_line(u, u**3)], axis=2)),
    }
    if not problem.layout.scale_factors:  # the model's ds absorb it but for what their prior holds back
        out["encoder_scale"] = _per_leg(u[:, :, None])
    slices = session_slices(problem.session)
    warming = np.zeros((problem.n_samples, N_LEGS, len(slices)))
    lengths = problem.session.leg_lengths + problem.nominal.length_offsets
    for s, rows in enumerate(slices):
        if rows.size > 2:
            t = np.linspace(-0.5, 0.5, rows.size)
            warming[rows, :, s] = t[:, None] * lengths[rows] / 1e3  # mm per m of leg over the session
    out["legs_warming"] = warming
    return out


def pitch_columns(lin: Linearized, lead_mm: float) -> np.ndarray:
    """(N, 6, 12) leg-space columns of a pitch error of lead ``lead_mm``: per leg, sin and cos of ``2 pi l/lead``."""
    phase = 2 * np.pi * lin.problem.session.leg_lengths / lead_mm
    return _per_leg(np.stack([np.sin(phase), np.cos(phase)], axis=2))


def _largest_leg(test: StructureTest, per_leg: int) -> str:
    """``; largest on leg k: x mm`` from the test's coefficients (``per_leg`` of them per leg, amplitudes)."""
    if test.coefficients is None or test.coefficients.size != N_LEGS * per_leg:
        return ""
    amplitude = np.sqrt(np.sum(test.coefficients.reshape(N_LEGS, per_leg) ** 2, axis=1))
    leg = int(np.argmax(amplitude))
    return f"; largest on leg {leg + 1}: {amplitude[leg]:.2g} mm"


def leg_space_tests(lin: Linearized, lead_mm: float | None = None) -> list[StructureTest]:
    """The leg-space tests these data can answer (module docstring), unflagged (the caller sets the family level);
    the pitch test at the declared lead ``lead_mm`` (mm), else over :data:`PITCH_LEADS_MM`."""
    # backlash given each leg's smooth function of its length: the sign of the change since the previous pose
    # follows the length itself (a long leg was more likely reached from a shorter one), so any pose-dependent
    # leg error (statics) would read as backlash
    backlash_given = np.concatenate([_per_leg(_stroke_position(lin)[:, :, None] ** p) for p in (1, 2)], axis=2)
    out = []
    for name, d in leg_space_effects(lin).items():
        X = leg_columns(lin, d)
        if name == "backlash":
            X = conditional_columns(lin, X, leg_columns(lin, backlash_given))
        test = score_test(lin, name, X, effect=LEG_EFFECTS[name])
        if test is None:
            continue
        if name == "legs_warming":  # one column common to all legs: no leg to name; told from a pose drift
            out.append(replace(test, **told_from_drift(lin, X)))
        else:
            out.append(replace(test, effect=test.effect + _largest_leg(test, d.shape[2] // N_LEGS)))
    pitch = pitch_test(lin, lead_mm)
    if pitch is not None:
        lead, best = pitch
        grid = ", ".join(f"{p:g}" for p in PITCH_LEADS_MM)
        tried = "the declared lead" if lead_mm is not None else f"tried: {grid} mm"
        effect = f"{LEG_EFFECTS['screw_pitch']} at a lead of {lead:g} mm ({tried})"
        out.append(replace(best, effect=effect + _largest_leg(best, 2)))
    return out


def told_from_drift(lin: Linearized, warming: np.ndarray) -> dict:
    """The legs-warming test's fields against a pose drift (``sample_order_trend``'s columns), each tested beyond
    the other at :data:`TELL_APART_P`, for whitened warming columns ``warming`` (N, 6, S).

    ``explained_by`` is ``"sample_order_trend"`` when the drift is needed beyond the warming and the warming not
    beyond the drift (the warming test is then not significant); ``alike`` is that name when neither is needed
    beyond the other (the prediction counts the larger reading); ``effect`` is the sentence with a clause giving
    both p-values (none when either cannot be tested beyond the other).
    """
    drift = leg_columns(lin, sample_order_trend(lin))
    beyond_drift = score_test(lin, "legs_warming", conditional_columns(lin, warming, drift), effect="")
    drift_beyond = score_test(lin, "sample_order_trend", conditional_columns(lin, drift, warming), effect="")
    effect = LEG_EFFECTS["legs_warming"]
    if beyond_drift is None or drift_beyond is None:
        return {"effect": effect}
    p_w, p_d = beyond_drift.p_value, drift_beyond.p_value
    figures = f"the warming beyond a drift: p = {p_w:.2g}; a drift beyond the warming: p = {p_d:.2g}"
    if p_d < TELL_APART_P <= p_w:
        explained = f"{effect}; a pose drift explains it, the warming adds nothing ({figures})"
        return {"effect": explained, "explained_by": "sample_order_trend"}
    if p_w < TELL_APART_P <= p_d:
        return {"effect": f"{effect}; told from a pose drift: the warming explains it ({figures})"}
    if p_w < TELL_APART_P:
        return {"effect": f"{effect}; beside a pose drift: both are needed ({figures})"}
    alike = f"{effect}; not told apart from a pose drift, which explains it as well ({figures})"
    return {"effect": alike, "alike": "sample_order_trend"}


def pitch_test(lin: Linearized, lead_mm: float | None = None) -> tuple[float, StructureTest] | None:
    """(lead mm, test) of the lead of :data:`PITCH_LEADS_MM` whose pitch columns score best, its p-value times
    the number of leads tried (Bonferroni within the grid), or None when no lead can be tested; with a declared
    ``lead_mm`` (mm), the test at that lead alone."""
    pitch = []
    for lead in PITCH_LEADS_MM if lead_mm is None else (lead_mm,):
        X = leg_columns(lin, pitch_columns(lin, lead))
        test = score_test(lin, "screw_pitch", X, effect=LEG_EFFECTS["screw_pitch"])
        if test is not None:
            pitch.append((lead, test))
    if not pitch:
        return None
    lead, best = min(pitch, key=lambda item: item[1].p_value)
    return lead, replace(best, p_value=min(1.0, best.p_value * len(pitch)))
