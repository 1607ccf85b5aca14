"""Stored Result documents (factors.result.schema, the readers of its blocks): a document written by today's
version (tests/fixtures/result-2026-12-25.json: four sessions, the gravity and backlash terms) still loads and
writes back every field it had; older documents without the fields later versions added load with the defaults
they imply; a malformed block is refused naming the field's path."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from app.core.formats import sanitize
from factors.result.document import CalibrationResult
from factors.result.schema import ResultPublic
from kinematics.errors import InputError
from tests.factors.result.test_document_round_trips import assert_same_document

FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "result-2026-12-25.json"


_REGISTRATION = {
    "base_T_tracker": [0.0] * 6,
    "platform_T_target": [0.0] * 6,
    "base_T_tracker_covariance": [[0.0] * 6] * 6,
    "platform_T_target_covariance": [[0.0] * 6] * 6,
}


@pytest.fixture(scope="module")
def stored() -> dict:
    return json.loads(FIXTURE.read_text())


def test_a_document_of_this_version_loads_and_writes_back_the_same(stored):
    ResultPublic.model_validate(stored)
    back = CalibrationResult.from_dict(copy.deepcopy(stored))
    assert back.conditions.terms == ("gravity",) and back.leg_terms.terms == ("backlash",)
    assert_same_document(json.loads(json.dumps(sanitize(back.to_dict()), allow_nan=False)), stored, keeps=True)


def test_blocks_without_the_later_fields_load_with_their_defaults(stored):
    old = copy.deepcopy(stored)
    for key in ("requirement", "repeatability_mm", "repeatability", "unseen"):
        del old["accuracy"][key]
    for block, keys in (("noise", ("redundancy", "fixed", "iterations")), ("quality", ("checks", "gate"))):
        for key in keys:
            del old[block][key]
    for block in ("conditions", "leg_terms"):
        for key in ("requested", "dropped"):
            del old[block][key]
    del old["leg_terms"]["approach"]
    back = CalibrationResult.from_dict(old)
    assert back.conditions.requested == back.conditions.terms == ("gravity",) and back.conditions.dropped == ()
    assert back.leg_terms.requested == ("backlash",) and back.leg_terms.approach == "sequence"
    assert back.accuracy.requirement is None and back.accuracy.repeatability_mm is None and back.accuracy.unseen == {}
    assert back.noise.iterations == 0 and back.noise.fixed == () and back.quality.gate and back.quality.checks == {}


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["leg_terms"]["tests"][0].update(p_value="small"), "leg_terms.tests[0].p_value"),
        (lambda d: d["leg_terms"].update(approach="sideways"), "leg_terms.approach"),
        (lambda d: d["leg_terms"].update(stroke_range_mm=[[600.0, 700.0], [600.0]]), "leg_terms.stroke_range_mm[1][1]"),
        (lambda d: d["conditions"].pop("range"), "conditions.range"),
        (lambda d: d["conditions"]["tests"][0].update(term="wind"), "conditions.tests[0].term"),
        (lambda d: d["accuracy"]["tests"][0].update(dof="many"), "accuracy.tests[0].dof"),
        (lambda d: d["accuracy"].update(reasons="none"), "accuracy.reasons"),
        (lambda d: d["noise"].update(iterations="several"), "noise.iterations"),
        (lambda d: d["quality"].update(usable="maybe"), "quality.usable"),
        (lambda d: d["noise"].pop("estimated"), "noise.estimated"),
        (
            lambda d: d.update(registration={**_REGISTRATION, "platform_T_target": "here"}),
            "registration.platform_T_target",
        ),
        (lambda d: d.update(registration={**_REGISTRATION, "gauge": 3}), "registration.gauge"),
    ],
)
def test_a_malformed_block_is_refused_naming_the_field(stored, edit, field):
    doc = copy.deepcopy(stored)
    edit(doc)
    with pytest.raises(InputError) as caught:
        CalibrationResult.from_dict(doc)
    assert caught.value.field == field, str(caught.value)
