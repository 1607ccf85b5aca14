"""``terms: "auto"``: choose the terms by how well they predict held-out data (docs/conditions.md).

Every identifiable candidate set (:data:`CANDIDATES`: static, gravity,
gravity-statics, thermal, thermal-plates and their combinations; then the leg
terms of :data:`kinematics.parameters.LEG_TERMS` and the per-leg scale errors
(``"scale"``, the 48-parameter model, unless the options have them) added to the
best of those, alone and together, each only when its leg-space test on the
best condition candidate's residuals points to it, p below
:data:`factors.thresholds.LEG_TERM_SCREEN_P`) is calibrated with its terms kept; each is
scored by its cross-validated prediction of held-out data
(:mod:`factors.accuracy.cross_validation`: leave one session out, or k-fold), the
raw mean squared pose misfit of the held-out clean samples in units of the
*declared* noise (the same for every candidate, so that a model whose
misfit inflated its learned noise is not flattered). A candidate is eligible
when it could be cross-validated and the likelihood-ratio test supports each of
its terms (the guard); the eligible candidate with the lowest score wins. When
an identifiable candidate cannot be cross-validated (too few sessions for the
redundancy it needs: four sessions and both terms), the candidates cannot be
compared fairly and the choice falls back to the likelihood-ratio tests alone
(``drop_unsupported_terms``) from the largest identifiable set; the table says so.

Cost: each candidate is fitted for scoring only (:mod:`factors.solve.candidate`: the numpy kernel's
final solve, no covariance or accuracy block), warm from the solved subset candidate that predicts best (its
solution, kept set and learned noise; the static model starts cold), and scored by the held-out misfit alone
(:func:`factors.accuracy.cross_validation.held_out_misfit`); the chosen set is then calibrated by the whole
pipeline, so the result is the plain calibration with those terms. A warm and a cold start each reach a
self-consistent kept set: for a model that describes the data they differ at most by a component at the
rejection threshold (a score within a few per cent); for a model that lacks a real effect (a misfit of many
noise sigmas) the kept set, and that candidate's score, can depend on the start, far from the winner's either
way (``subcal bench conditions`` counts the trials where the choice differs from cold candidates').
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from itertools import combinations
from typing import Any

import numpy as np

from factors.accuracy.cross_validation import held_out_misfit
from factors.accuracy.leg_space_tests import leg_space_tests, pitch_test
from factors.options import CalibrationOptions
from factors.problem.linearized import CalibrationFit, Linearized
from factors.result.document import CalibrationResult
from factors.solve.candidate import SCALE, fit_candidate
from factors.terms.fit import TermTest, check_terms
from factors.terms.smoothness import shaped_candidate
from factors.thresholds import LEG_TERM_SCREEN_P
from kinematics.campaign import combine_sessions
from kinematics.errors import InputError
from kinematics.parameters import LEG_TERMS
from kinematics.session import Session

CANDIDATES: tuple[tuple[str, ...], ...] = (
    (),
    ("gravity",),
    ("gravity", "gravity-statics"),
    ("thermal",),
    ("thermal", "thermal-plates"),
    ("gravity", "thermal"),
    ("gravity", "gravity-statics", "thermal"),
    ("gravity", "thermal", "thermal-plates"),
    ("gravity", "gravity-statics", "thermal", "thermal-plates"),
)


# the leg-space test (factors.accuracy.leg_space_tests) whose effect each added term models
SCREENING_TEST = {
    "backlash": "backlash",
    "pitch": "screw_pitch",
    "stroke": "stroke_nonlinearity",
    SCALE: "encoder_scale",
}


@dataclass(frozen=True)
class _Candidate:
    """A candidate's fit, the tests of its terms, its held-out RMS misfit ((mm, deg), or None) and its
    linearisation at the learned noise."""

    fit: CalibrationFit
    tests: list[TermTest]
    held_out: tuple[float, float] | None
    lin: Linearized

    @classmethod
    def of(cls, fit: CalibrationFit, tests: list[TermTest]) -> _Candidate:
        lin = fit.linearize(fit.variance_factor()[0])
        ms, _ = held_out_misfit(lin)
        held_out = None if ms is None else (float(np.sqrt(ms[0])), float(np.rad2deg(np.sqrt(ms[1]))))
        return cls(fit, tests, held_out, lin)

    def score(self, noise) -> float | None:
        """Held-out misfit per clean sample in declared-noise units (position and orientation), or None."""
        if self.held_out is None:
            return None
        return float((self.held_out[0] / noise.position_mm) ** 2 + (self.held_out[1] / noise.orientation_deg) ** 2)


def _row(terms: tuple[str, ...], candidate: _Candidate | None, reason: str, noise) -> dict[str, Any]:
    """One line of the candidates' table."""
    row: dict[str, Any] = {"terms": list(terms), "identifiable": candidate is not None, "reason": reason}
    if candidate is None:
        return {**row, "eligible": False}
    cv = candidate.held_out
    supported = {t.term: bool(t.supported) for t in candidate.tests}
    score = candidate.score(noise)
    eligible = score is not None and all(supported.values())
    if not eligible and not reason:
        reason = "not cross-validated" if score is None else "a term the likelihood-ratio test does not support"
    return {
        **row,
        "cross_validated": cv is not None,
        "held_out_rms_position_mm": None if cv is None else cv[0],
        "held_out_rms_orientation_deg": None if cv is None else cv[1],
        "score": score,
        "supported": supported,
        "eligible": eligible,
        "reason": reason,
    }


def _nested(terms: tuple[str, ...], done: dict[tuple[str, ...], _Candidate], noise) -> CalibrationFit | None:
    """The warm start of candidate ``terms``: the solved candidate of a subset of its terms that predicts best
    (the larger on a tie or without scores), or None (the static model starts cold)."""
    subsets = [t for t in done if set(t) < set(terms)]
    if not subsets:
        return None
    scores = {t: done[t].score(noise) for t in subsets}
    return done[min(subsets, key=lambda t: (float("inf") if scores[t] is None else scores[t], -len(t)))].fit


def choose_terms(
    session: Session | Sequence[Session],
    options: CalibrationOptions,
    calibrate: Callable[[Session | Sequence[Session], CalibrationOptions], CalibrationResult],
    warm: bool = True,
) -> CalibrationResult:
    """The calibration with the condition terms chosen as the module docstring says, with its ``term_selection``
    block (every candidate, the chosen set and why); ``calibrate`` is :func:`factors.solve.pipeline.calibrate`.
    ``warm``: each candidate starts from a nested candidate's fit (False: every one from the nominal, as a
    cold calibration does; what ``subcal bench conditions`` compares the choices with)."""
    start = time.perf_counter()
    combined = session if isinstance(session, Session) else combine_sessions(session)
    noise = combined.noise
    done: dict[tuple[str, ...], _Candidate] = {}
    rows = []

    def consider(terms: tuple[str, ...], fitting: CalibrationOptions) -> None:
        try:
            check_terms(combined, terms)
        except InputError as exc:
            rows.append(_row(terms, None, exc.message, noise))
            return
        nested = _nested(terms, done, noise) if warm else None
        done[terms] = _Candidate.of(*_fit_shaped(combined, fitting, terms, nested))
        rows.append(_row(terms, done[terms], "", noise))

    for terms in CANDIDATES:
        consider(terms, options)
    legs, lead = _leg_candidates(rows, done, options)
    fitting = options if options.pitch_lead_mm is not None else options.model_copy(update={"pitch_lead_mm": lead})
    for terms, unfitted in legs:
        if unfitted:  # not fitted: whether it is identifiable is not asked
            rows.append({**_row(terms, None, unfitted, noise), "identifiable": None})
        else:
            consider(terms, fitting)
    eligible = [r for r in rows if r["eligible"]]
    unscored = ["+".join(r["terms"]) or "static" for r in rows if r["identifiable"] and not r["cross_validated"]]
    if eligible and not unscored:
        best = min(eligible, key=lambda r: r["score"])
        chosen = calibrate(session, _options_for(options, best["terms"], False, lead))
        why = _why(best, eligible, rows)
    else:
        largest = max(done, key=len)
        chosen = calibrate(session, _options_for(options, largest, True, lead))
        why = (
            f"{', '.join(unscored)} could not be cross-validated (too few sessions for the redundancy it needs), so "
            f"the candidates cannot be compared: chosen by the likelihood-ratio tests alone from "
            f"{'+'.join(largest) or 'static'}"
        )
    # "chosen" is what options.terms takes; the scale errors are the scale_factors option
    scaled = chosen.layout.scale_factors and not options.scale_factors
    selection = {
        "candidates": rows,
        "chosen": list(chosen.layout.model_terms),
        "scale_factors_chosen": scaled,
        "why": why,
    }
    timings = {**chosen.timings_s, "term_selection": time.perf_counter() - start}
    warnings = [*chosen.warnings, f"terms chosen automatically: {why}"]
    return replace(chosen, term_selection=selection, timings_s=timings, warnings=warnings)


def _fit_shaped(session: Session, options: CalibrationOptions, terms: tuple[str, ...], nested):
    """:func:`factors.solve.candidate.fit_candidate`, its stroke term with the spline part the calibration would
    take (:func:`factors.terms.smoothness.shaped_candidate`): (fit, the quadratic's term tests)."""
    fit, tests = fit_candidate(session, options, terms, nested)
    return shaped_candidate(fit_candidate, session, options, terms, fit), tests


def _leg_candidates(rows: list[dict[str, Any]], done: dict, options: CalibrationOptions):
    """The candidates with the leg terms and the scale errors, each with why it is not fitted ("": fit it), and
    the pitch term's lead (mm, or None).

    After the condition terms: added to the best condition candidate, alone and together (not a table tripled;
    they depend on the commands, not on the conditions). Together, each must be supported given the other: a
    leg's scale error partly reads as backlash (the sign of a change follows the length), so the pair tells them
    apart."""
    scored = [r for r in rows if r["eligible"]]
    best = tuple(min(scored, key=lambda r: r["score"])["terms"]) if scored else ()
    extras = [*LEG_TERMS, *([] if options.scale_factors else [SCALE])]
    unindicated, lead = _screen(done.get(best), extras, options.pitch_lead_mm)
    candidates = [  # every combination of the indicated ones; each one not indicated once, saying why
        ((*best, *added), unindicated.get(added[0], ""))
        for k in range(1, len(extras) + 1)
        for added in combinations(extras, k)
        if not set(added) & set(unindicated) or (k == 1 and added[0] in unindicated)
    ]
    return candidates, lead


def _screen(base: _Candidate | None, extras: list[str], lead: float | None) -> tuple[dict[str, str], float | None]:
    """Why each of ``extras`` is not worth a fit: its leg-space test on ``base``'s residuals has a p-value of at
    least :data:`LEG_TERM_SCREEN_P` (a fit per extra and pair costs what a condition candidate does, and data
    without the effect do not need it). An extra whose test these data cannot answer is fitted. With them, the
    pitch term's lead: the declared ``lead`` (mm), else the lead the pitch test found (None: pitch not fitted)."""
    p = {} if base is None else {t.name: t.p_value for t in leg_space_tests(base.lin, lead)}
    out = {}
    for extra in extras:
        p_value = p.get(SCREENING_TEST[extra])
        if p_value is not None and p_value >= LEG_TERM_SCREEN_P:
            out[extra] = (
                f"not fitted: the {SCREENING_TEST[extra]} test on the residuals without {extra} has p = "
                f"{p_value:.2g} (fitted below {LEG_TERM_SCREEN_P:g})"
            )
    if lead is None and "pitch" in extras and "pitch" not in out:  # the grid's best lead, only when it is needed
        found = None if base is None else pitch_test(base.lin)
        lead = None if found is None else found[0]
        if lead is None:
            out["pitch"] = "not fitted: no lead declared (options.pitch_lead_mm) or found by the pitch test"
    return out, lead


def _options_for(options: CalibrationOptions, terms, drop: bool, lead: float | None = None) -> CalibrationOptions:
    """``options`` calibrating a candidate's ``terms`` (:data:`SCALE` among them: with the scale errors; the pitch
    term at ``lead`` mm when the options declare none)."""
    update = {"terms": [t for t in terms if t != SCALE], "drop_unsupported_terms": drop}
    if "pitch" in terms and options.pitch_lead_mm is None:
        update["pitch_lead_mm"] = lead
    return options.model_copy(update={**update, "scale_factors": options.scale_factors or SCALE in terms})


def _why(best: dict[str, Any], eligible: list[dict[str, Any]], rows: list[dict[str, Any]]) -> str:
    """Why the eligible candidate ``best`` was chosen, in words: what it beat, and the test of its terms (the
    static model has none to test)."""
    name = "+".join(best["terms"]) or "static"
    score = f"score {best['score']:.3g} in declared-noise units per sample"
    others = ", ".join(f"{'+'.join(r['terms']) or 'static'} {r['score']:.3g}" for r in eligible if r is not best)
    if others:
        why = f"{name} predicts held-out data best ({score}; {others})"
    else:
        reasons = sorted({r["reason"] for r in rows if r is not best and r["reason"]})
        why = f"{name} is the only candidate eligible ({score}; the others: {'; '.join(reasons) or 'not eligible'})"
    if best["terms"]:
        return why + " and the likelihood-ratio test supports each of its terms"
    return why + "; the static model has no terms to test"


def selection_table(selection: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """(terms, held-out RMS mm / deg, score, verdict) rows of a ``term_selection`` block, for reports."""
    out = []
    for row in selection["candidates"]:
        terms = "+".join(row["terms"]) or "static"
        if row.get("held_out_rms_position_mm") is None:
            out.append((terms, "-", "-", row["reason"] or "-"))
            continue
        rms = f"{row['held_out_rms_position_mm']:.4f} / {row['held_out_rms_orientation_deg']:.5f}"
        chosen = selection["chosen"] + ([SCALE] if selection.get("scale_factors_chosen") else [])
        verdict = "chosen" if row["terms"] == chosen else (row["reason"] or "eligible, scored worse")
        out.append((terms, rms, f"{row['score']:.3g}", verdict))
    return out
