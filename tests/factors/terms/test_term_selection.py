"""``terms: "auto"``: the condition terms chosen by how well they predict held-out sessions (seeded)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import pytest

from factors.options import CalibrationOptions
from factors.result.document import CalibrationResult
from factors.solve.pipeline import calibrate
from factors.terms.selection import CANDIDATES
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
    assert [tuple(row["terms"]) for row in selection["candidates"]] == list(CANDIDATES)
    scores = {tuple(row["terms"]): row["score"] for row in selection["candidates"]}
    assert scores[("gravity", "thermal")] == min(scores.values())
    assert "predicts held-out sessions best" in selection["why"]
    assert any("chosen automatically" in w for w in r.warnings)
    back = CalibrationResult.from_dict(r.to_dict())
    assert back.term_selection == selection


def test_a_machine_without_terms_stays_static():
    r = calibrate(sessions(1, terms=()), AUTO)
    assert r.term_selection["chosen"] == [] and r.conditions is None
    assert "supports each of its terms" not in r.term_selection["why"]
    unsupported = [row for row in r.term_selection["candidates"] if row["terms"] and not row["eligible"]]
    assert unsupported and all("does not support" in row["reason"] for row in unsupported)


def test_four_sessions_fall_back_to_the_likelihood_ratio_tests():
    r = calibrate(sessions(0, conditions=FOUR), AUTO)
    assert "could not be cross-validated" in r.term_selection["why"]
    assert r.term_selection["chosen"] == ["gravity", "thermal"]


def test_without_conditions_only_the_static_model_is_a_candidate():
    plain = [replace(s, conditions=None) for s in sessions(2)]
    r = calibrate(plain, AUTO)
    rows = r.term_selection["candidates"]
    assert r.term_selection["chosen"] == [] and [row["identifiable"] for row in rows] == [
        not terms for terms in CANDIDATES
    ]
    assert "need conditions" in rows[1]["reason"]
    why = r.term_selection["why"]  # no term test to speak of, and no other candidate beaten
    assert "static is the only candidate eligible" in why and "need conditions" in why
    assert "supports each of its terms" not in why and "no condition terms to test" in why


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
    assert "condition terms chosen automatically" in p.stderr
    assert json.loads(out.read_text())["term_selection"]["chosen"] == ["gravity", "thermal"]


@pytest.mark.slow
def test_selection_rates_over_seeds():
    """Both terms, gravity only, thermal only, none: the true set chosen in >= 9 of 10 seeded trials each."""
    for terms in (("gravity", "thermal"), ("gravity",), ("thermal",), ()):
        chosen = [tuple(calibrate(sessions(100 + s, terms=terms), AUTO).term_selection["chosen"]) for s in range(10)]
        assert sum(c == terms for c in chosen) >= 9, (terms, chosen)
