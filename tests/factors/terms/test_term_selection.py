"""``terms: "auto"``: the condition terms chosen by how well they predict held-out sessions (seeded)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from factors.accuracy.cross_validation import cross_validate, held_out_misfit
from factors.options import CalibrationOptions
from factors.result.document import CalibrationResult
from factors.solve.candidate import fit_candidate
from factors.solve.pipeline import calibrate
from factors.terms.selection import CANDIDATES, choose_terms
from kinematics.campaign import combine_sessions
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign

PAPER = PRESETS["paper"]
FOUR = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))
SIX = (*FOUR, (30.0, 18.0), (60.0, 8.0))
AUTO = CalibrationOptions(terms="auto")


def sessions(seed: int, terms=("gravity", "thermal"), conditions=SIX):
    c = simulate_conditions_campaign(
        PAPER.geometry, PAPER.workspace, noise_for_level("mid"), conditions, seed=seed, terms=terms
    )
    return c.sessions


def test_a_machine_with_both_terms_gets_both_and_the_table_says_why():
    r = calibrate(sessions(0), AUTO)
    selection = r.term_selection
    assert selection["chosen"] == ["gravity", "thermal"] == list(r.layout.terms)
    # the condition candidates, then the leg terms and the scale errors added to the best of them: each once
    # (fitted, or why not), and every combination of those fitted. No play, pitch or stroke error here. The
    # simulator's thermal truth vanishes at 20 C, the model's reference is the data's mean (12.7 C), so at the
    # reference the legs carry a scale of alpha x 7.3 K, about 90 ppm, that the offsets absorb but for ~0.002 mm:
    # this seed's scale candidate is fitted, supported, predicts 0.6 % better and is chosen (a real, small effect)
    tried = [tuple(row["terms"]) for row in selection["candidates"]]
    best = ("gravity", "thermal")
    extras = ("backlash", "pitch", "stroke", "scale")
    assert tried[: len(CANDIDATES)] == list(CANDIDATES)
    added = tried[len(CANDIDATES) :]
    assert [t for t in added if len(t) == 3] == [(*best, e) for e in extras]
    rows = {tuple(row["terms"]): row for row in selection["candidates"]}
    fitted = {t[-1] for t in added if len(t) == 3 and rows[t]["identifiable"] is not None}
    assert {e for t in added if len(t) > 3 for e in t[2:]} <= fitted and "scale" in fitted
    assert not rows[(*best, "backlash")]["eligible"] and not rows[(*best, "pitch")]["eligible"]
    scores = {terms: row["score"] for terms, row in rows.items() if row["eligible"]}
    winner = (*best, "scale") if selection["scale_factors_chosen"] else best
    assert scores[winner] == min(scores.values()) and r.layout.scale_factors == selection["scale_factors_chosen"]
    assert "predicts held-out data best" in selection["why"]
    assert any("chosen automatically" in w for w in r.warnings)
    back = CalibrationResult.from_dict(r.to_dict())
    assert back.term_selection == selection


def test_a_machine_without_terms_stays_static():
    r = calibrate(sessions(1, terms=()), AUTO)
    assert r.term_selection["chosen"] == [] and r.conditions is None
    assert "supports each of its terms" not in r.term_selection["why"]
    rows = r.term_selection["candidates"]
    unsupported = [row for row in rows if row["terms"] and row["identifiable"] and not row["eligible"]]
    assert unsupported and all("does not support" in row["reason"] for row in unsupported)
    # no play, no scale error: the leg-space tests do not point to the leg terms, which are not fitted
    screened = [row for row in rows if row["identifiable"] is None]
    assert [row["terms"][-1] for row in screened] == ["backlash", "pitch", "stroke", "scale"]
    assert all("not fitted" in row["reason"] and "has p = " in row["reason"] for row in screened)


def test_four_sessions_fall_back_to_the_likelihood_ratio_tests():
    r = calibrate(sessions(0, conditions=FOUR), AUTO)
    assert "could not be cross-validated" in r.term_selection["why"]
    assert r.term_selection["chosen"] == ["gravity", "thermal"]


def test_without_conditions_only_the_static_model_and_the_leg_terms_are_candidates():
    plain = [replace(s, conditions=None) for s in sessions(2)]
    r = calibrate(plain, AUTO)
    rows = r.term_selection["candidates"]
    assert r.term_selection["chosen"] == [] and [row["identifiable"] for row in rows[: len(CANDIDATES)]] == [
        not terms for terms in CANDIDATES
    ]
    # the leg terms and the scale errors need no conditions; this machine has none of them, and its leg-space
    # tests say so: none is fitted
    assert [row["terms"] for row in rows[-4:]] == [["backlash"], ["pitch"], ["stroke"], ["scale"]]
    assert [row["identifiable"] for row in rows[-4:]] == [None] * 4
    assert "need conditions" in rows[1]["reason"]
    why = r.term_selection["why"]  # no term test to speak of, and no other candidate beaten
    assert "static is the only candidate eligible" in why and "need conditions" in why
    assert "supports each of its terms" not in why and "no terms to test" in why


def test_auto_is_the_only_word_accepted():
    assert CalibrationOptions.from_dict({"terms": "auto"}).terms == "auto"
    with pytest.raises(InputError) as err:
        CalibrationOptions.from_dict({"terms": "automatic"})
    assert err.value.field.startswith("options.terms")


def test_the_cli_takes_terms_auto(tmp_path):
    paths = []
    for k, s in enumerate(sessions(3)):
        path = tmp_path / f"s{k}.json"
        path.write_text(json.dumps(s.to_dict()))
        paths.append(str(path))
    out = tmp_path / "r.json"
    p = subprocess.run(
        [sys.executable, "-m", "app", "calibrate", *paths, "--terms", "auto", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert "terms chosen automatically" in p.stderr
    assert json.loads(out.read_text())["term_selection"]["chosen"] == ["gravity", "thermal"]


@pytest.mark.slow
def test_selection_rates_over_seeds():
    """Both terms, gravity only, thermal only, none: the true condition terms chosen in >= 9 of 10 seeded trials
    each; the scale errors at most once in 10 where the truth has no thermal term (with it, the legs carry a real
    ~90 ppm scale at the model's reference: docs/conditions.md, "Choosing the terms")."""
    for terms in (("gravity", "thermal"), ("gravity",), ("thermal",), ()):
        selections = [calibrate(sessions(100 + s, terms=terms), AUTO).term_selection for s in range(10)]
        chosen = [tuple(x["chosen"]) for x in selections]
        assert sum(c == terms for c in chosen) >= 9, (terms, chosen)
        if "thermal" not in terms:
            assert sum(x["scale_factors_chosen"] for x in selections) <= 1, terms


# --- the warm start (factors.solve.candidate) ------------------------------------------------------------------


def test_auto_returns_the_plain_calibration_with_the_chosen_terms():
    data = sessions(2)
    auto = calibrate(data, AUTO)
    chosen = auto.term_selection
    options = CalibrationOptions(
        terms=chosen["chosen"], scale_factors=chosen["scale_factors_chosen"], drop_unsupported_terms=False
    )
    plain = calibrate(data, options)
    assert np.array_equal(auto.theta, plain.theta) and np.array_equal(auto.covariance, plain.covariance)
    assert auto.accuracy.predicted_position_mm == plain.accuracy.predicted_position_mm


@pytest.mark.parametrize("seed, terms", [(3, ("gravity", "thermal")), (4, ("gravity",)), (5, ())])
def test_warm_candidates_choose_and_score_as_cold_candidates(seed, terms):
    """Candidates warm from a nested fit choose the set cold ones choose; a candidate that describes the data
    scores within 5 % either way: both starts reach a self-consistent kept set, and a component at the rejection
    threshold may be kept by one and not the other (seed 3: one component at 3.5 sigma, which takes its sample
    out of the clean held-out set and moves the score 2 %)."""
    data = sessions(seed, terms=terms)
    warm = choose_terms(data, AUTO, calibrate).term_selection
    cold = choose_terms(data, AUTO, calibrate, warm=False).term_selection
    assert warm["chosen"] == cold["chosen"] == list(terms)
    score = {tuple(r["terms"]): r.get("score") for r in cold["candidates"]}
    for row in warm["candidates"]:
        # models with the true terms (and possibly more), fitted by both (the leg terms' screen may differ at its
        # level: it reads each start's own base candidate)
        if set(row["terms"]) >= set(terms) and row.get("score") is not None and score[tuple(row["terms"])]:
            assert row["score"] == pytest.approx(score[tuple(row["terms"])], rel=0.05), row["terms"]


def test_a_candidate_warm_from_its_own_solution_stays_there():
    """The warm path (IRLS skipped, kept set decided at the start, noise rounds from the nested noise) started at a
    cold fit's own solution and noise returns that solution: within 1e-6 of its posterior sigma, same kept set."""
    session = combine_sessions(sessions(6))
    terms = ("gravity", "thermal")
    cold, _ = fit_candidate(session, AUTO, terms)
    warm, _ = fit_candidate(session, AUTO, terms, nested=cold)
    sigma = np.sqrt(np.diag(np.linalg.inv(cold.problem.information(cold.state, cold.weights)[0])))
    n = cold.problem.n_params
    assert np.array_equal(warm.weights, cold.weights)
    assert np.max(np.abs(warm.state.theta - cold.state.theta) / sigma[:n]) < 1e-6


def test_the_held_out_misfit_is_the_cross_validations_observed_misfit():
    session = combine_sessions(sessions(7))
    fit, _ = fit_candidate(session, AUTO, ("gravity", "thermal"))
    lin = fit.linearize(fit.variance_factor()[0])
    cv, reason = cross_validate(lin)
    misfit, same_reason = held_out_misfit(lin)
    assert reason is same_reason is None
    assert misfit == pytest.approx([cv.observed_position_ms, cv.observed_orientation_ms], rel=1e-12)
