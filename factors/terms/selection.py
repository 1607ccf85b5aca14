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
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from factors.options import CalibrationOptions
from factors.result.document import CalibrationResult
from factors.terms.fit import check_terms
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


def _score(result: CalibrationResult, noise) -> float | None:
    """Held-out misfit per clean sample in declared-noise units (position and orientation), or None."""
    cv = result.accuracy.cross_validation if result.accuracy is not None else None
    if cv is None:
        return None
    position = (cv["held_out_rms_position_mm"] / noise.position_mm) ** 2
    orientation = (cv["held_out_rms_orientation_deg"] / noise.orientation_deg) ** 2
    return float(position + orientation)


def _row(terms: tuple[str, ...], result: CalibrationResult | None, reason: str, noise) -> dict[str, Any]:
    """One line of the candidates' table."""
    row: dict[str, Any] = {"terms": list(terms), "identifiable": result is not None, "reason": reason}
    if result is None:
        return {**row, "eligible": False}
    cv = result.accuracy.cross_validation if result.accuracy is not None else None
    supported = {t.term: bool(t.supported) for t in (result.conditions.tests if result.conditions else ())}
    score = _score(result, noise)
    eligible = score is not None and all(supported.values())
    if not eligible and not reason:
        reason = "not cross-validated" if score is None else "a term the likelihood-ratio test does not support"
    return {
        **row,
        "cross_validated": cv is not None,
        "held_out_rms_position_mm": None if cv is None else cv["held_out_rms_position_mm"],
        "held_out_rms_orientation_deg": None if cv is None else cv["held_out_rms_orientation_deg"],
        "score": score,
        "supported": supported,
        "eligible": eligible,
        "reason": reason,
    }


def choose_terms(
    session: Session | Sequence[Session],
    options: CalibrationOptions,
    calibrate: Callable[[Session | Sequence[Session], CalibrationOptions], CalibrationResult],
) -> CalibrationResult:
    """The calibration with the condition terms chosen as the module docstring says, with its ``term_selection``
    block (every candidate, the chosen set and why); ``calibrate`` is :func:`factors.solve.pipeline.calibrate`."""
    start = time.perf_counter()
    combined = session if isinstance(session, Session) else combine_sessions(session)
    noise = combined.noise
    results: dict[tuple[str, ...], CalibrationResult] = {}
    rows = []
    for terms in CANDIDATES:
        try:
            check_terms(combined, terms)
        except InputError as exc:
            rows.append(_row(terms, None, exc.message, noise))
            continue
        fixed = options.model_copy(update={"terms": list(terms), "drop_unsupported_terms": False})
        results[terms] = calibrate(session, fixed)
        rows.append(_row(terms, results[terms], "", noise))
    eligible = [r for r in rows if r["eligible"]]
    unscored = ["+".join(r["terms"]) or "static" for r in rows if r["identifiable"] and not r["cross_validated"]]
    if eligible and not unscored:
        best = min(eligible, key=lambda r: r["score"])
        chosen = results[tuple(best["terms"])]
        why = _why(best, eligible, rows)
    else:
        largest = max(results, key=len)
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
