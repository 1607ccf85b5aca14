"""Stored collimation model documents (factors.collimation.schema, CollimationModel.from_dict): a document written
by today's version (tests/fixtures/collimation-2026-12-25.json: 100 rows, terms by auto, temperature confounded
with time) still loads and writes back every field it had; older documents without the fields later versions
added load with the defaults they imply; a malformed document is refused naming the field's path."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from app.core.formats import sanitize
from factors.collimation.fit import fit_collimation
from factors.collimation.model import CollimationModel
from factors.collimation.schema import CollimationModelPublic
from factors.collimation.simulate import simulate_collimation
from kinematics.errors import InputError
from tests.factors.result.test_document_round_trips import assert_same_document

FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "collimation-2026-12-25.json"


@pytest.fixture(scope="module")
def stored() -> dict:
    return json.loads(FIXTURE.read_text())


def _json(doc: dict) -> dict:
    return json.loads(json.dumps(sanitize(doc), allow_nan=False))


def test_a_model_of_this_version_loads_and_writes_back_the_same(stored):
    CollimationModelPublic.model_validate(stored)
    back = CollimationModel.from_dict(copy.deepcopy(stored))
    assert back.confounded and set(back.axes) == set(stored["axes"])
    assert_same_document(_json(back.to_dict()), stored, keeps=True)


def test_a_fitted_model_is_what_the_schema_describes():
    model = fit_collimation(simulate_collimation(80, seed=2).data)
    doc = _json(model.to_dict())
    CollimationModelPublic.model_validate(doc)
    back = CollimationModel.from_dict(doc)
    for axis, fit in model.axes.items():
        np.testing.assert_array_equal(back.axes[axis].coefficients, fit.coefficients)
        np.testing.assert_array_equal(back.axes[axis].covariance, fit.covariance)


def test_a_model_without_the_later_fields_loads_with_their_defaults(stored):
    old = copy.deepcopy(stored)
    for key in ("outlier_threshold", "reasons", "warnings", "time_origin_s", "temperature_time_r"):
        del old[key]
    for axis in old["axes"].values():
        for key in ("standard_errors", "correlation", "prediction_scale", "adequacy", "candidates", "alternative"):
            axis.pop(key, None)
    back = CollimationModel.from_dict(old)
    assert np.isnan(back.outlier_threshold) and back.reasons == [] and back.time_origin_s is None
    assert all(fit.adequacy == {} and fit.alternative is None for fit in back.axes.values())


@pytest.mark.parametrize(
    ("spoil", "field"),
    [
        (lambda d: d["axes"]["x_mm"].pop("covariance"), "collimation.axes.x_mm.covariance"),
        (lambda d: d["axes"]["x_mm"]["covariance"].pop(), "collimation.axes.x_mm"),
        (lambda d: d["axes"]["x_mm"]["terms"].append("cos_3el"), "collimation.axes.x_mm.terms[4]"),
        (lambda d: d["axes"].update(w_mm=d["axes"]["x_mm"]), "collimation.axes.w_mm"),
        (lambda d: d.update(n_rows="many"), "collimation.n_rows"),
        (lambda d: d.pop("confounded"), "collimation.confounded"),
    ],
)
def test_a_malformed_model_is_refused_naming_the_field(stored, spoil, field):
    doc = copy.deepcopy(stored)
    spoil(doc)
    with pytest.raises(InputError) as exc:
        CollimationModel.from_dict(doc)
    assert exc.value.field.startswith(field), (exc.value.field, exc.value.message)


def test_a_document_of_another_kind_is_refused_as_not_a_collimation_model(stored):
    with pytest.raises(InputError) as exc:
        CollimationModel.from_dict({**stored, "format": "subcal-result/1"})
    assert exc.value.field == "collimation" and "subcal collimation fit" in exc.value.message
