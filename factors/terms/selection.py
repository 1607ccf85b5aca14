"""``terms: "auto"``: choose the condition terms by how well they predict held-out sessions (docs/conditions.md).

Every identifiable candidate set (:data:`CANDIDATES`: static, gravity,
gravity-statics, thermal, thermal-plates and their combinations) is calibrated
with its terms kept; each is scored by its cross-validated prediction of
held-out data (:mod:`factors.accuracy.cross_validation`: leave one session out), the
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
from typing import Any

import numpy as np

from factors.accuracy.cross_validation import held_out_misfit
from factors.options import CalibrationOptions
from factors.problem.linearized import CalibrationFit
from factors.result.document import CalibrationResult
from factors.solve.candidate import fit_candidate
from factors.terms.fit import TermTest, check_terms
from kinematics.campaign import combine_sessions
from kinematics.errors import InputError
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


@dataclass(frozen=True)
class _Candidate:
    """A candidate's fit, the tests of its terms and its held-out RMS misfit ((mm, deg), or None)."""

    fit: CalibrationFit
    tests: list[TermTest]
    held_out: tuple[float, float] | None

    @classmethod
    def of(cls, fit: CalibrationFit, tests: list[TermTest]) -> _Candidate:
        ms, _ = held_out_misfit(fit.linearize(fit.variance_factor()[0]))
        return cls(fit, tests, None if ms is None else (float(np.sqrt(ms[0])), float(np.rad2deg(np.sqrt(ms[1])))))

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
    for terms in CANDIDATES:
        try:
            check_terms(combined, terms)
        except InputError as exc:
            rows.append(_row(terms, None, exc.message, noise))
            continue
        nested = _nested(terms, done, noise) if warm else None
        done[terms] = _Candidate.of(*fit_candidate(combined, options, terms, nested))
        rows.append(_row(terms, done[terms], "", noise))
    eligible = [r for r in rows if r["eligible"]]
    unscored = ["+".join(r["terms"]) or "static" for r in rows if r["identifiable"] and not r["cross_validated"]]
    if eligible and not unscored:
        best = min(eligible, key=lambda r: r["score"])
        fixed = options.model_copy(update={"terms": best["terms"], "drop_unsupported_terms": False})
        chosen = calibrate(session, fixed)
        why = _why(best, eligible, rows)
    else:
        largest = max(done, key=len)
        chosen = calibrate(session, options.model_copy(update={"terms": list(largest), "drop_unsupported_terms": True}))
        why = (
            f"{', '.join(unscored)} could not be cross-validated (too few sessions for the redundancy it needs), so "
            f"the candidates cannot be compared: chosen by the likelihood-ratio tests alone from "
            f"{'+'.join(largest) or 'static'}"
        )
    selection = {"candidates": rows, "chosen": list(chosen.layout.terms), "why": why}
    timings = {**chosen.timings_s, "term_selection": time.perf_counter() - start}
    warnings = [*chosen.warnings, f"condition terms chosen automatically: {why}"]
    return replace(chosen, term_selection=selection, timings_s=timings, warnings=warnings)


def _why(best: dict[str, Any], eligible: list[dict[str, Any]], rows: list[dict[str, Any]]) -> str:
    """Why the eligible candidate ``best`` was chosen, in words: what it beat, and the test of its terms (the
    static model has none to test)."""
    name = "+".join(best["terms"]) or "static"
    score = f"score {best['score']:.3g} in declared-noise units per sample"
    others = ", ".join(f"{'+'.join(r['terms']) or 'static'} {r['score']:.3g}" for r in eligible if r is not best)
    if others:
        why = f"{name} predicts held-out sessions best ({score}; {others})"
    else:
        reasons = sorted({r["reason"] for r in rows if r is not best and r["reason"]})
        why = f"{name} is the only candidate eligible ({score}; the others: {'; '.join(reasons) or 'not eligible'})"
    if best["terms"]:
        return why + " and the likelihood-ratio test supports each of its terms"
    return why + "; the static model has no condition terms to test"


def selection_table(selection: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """(terms, held-out RMS mm / deg, score, verdict) rows of a ``term_selection`` block, for reports."""
    out = []
    for row in selection["candidates"]:
        terms = "+".join(row["terms"]) or "static"
        if row.get("held_out_rms_position_mm") is None:
            out.append((terms, "-", "-", row["reason"] or "-"))
            continue
        rms = f"{row['held_out_rms_position_mm']:.4f} / {row['held_out_rms_orientation_deg']:.5f}"
        verdict = "chosen" if row["terms"] == selection["chosen"] else (row["reason"] or "eligible, scored worse")
        out.append((terms, rms, f"{row['score']:.3g}", verdict))
    return out
