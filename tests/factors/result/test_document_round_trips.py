"""Round trips of every document type: typed object -> document (JSON) -> typed object -> the same document."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from app.core.formats import sanitize
from factors.options import CalibrationOptions
from factors.result.document import CalibrationResult
from factors.result.registration import Registration
from factors.result.schema import ResultPublic
from factors.result.validation import Validation, validate_model
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS, Geometry
from kinematics.session import Session
from kinematics.simulate import noise_for_level, simulate_campaign

PAPER = PRESETS["paper"]


def _json(doc):
    return json.loads(json.dumps(sanitize(doc), allow_nan=False))


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=40, seed=23)


def assert_same_document(a, b, path="", keeps=False):
    """Equal structure and strings; numbers equal to 1e-12 (poses pass through deg -> rad -> deg). ``keeps``: ``a``
    may have fields ``b`` lacks (a later version adds fields; it must not lose or change one)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and (set(b) <= set(a) if keeps else set(a) == set(b)), (path, set(a) ^ set(b))
        for k in b:
            assert_same_document(a[k], b[k], f"{path}.{k}", keeps)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_document(x, y, f"{path}[{k}]", keeps)
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12), path
    else:
        assert a == b, path


def _round_trip(result: CalibrationResult) -> None:
    doc = _json(result.to_dict())
    back = CalibrationResult.from_dict(doc)
    assert_same_document(_json(back.to_dict()), doc)
    np.testing.assert_array_equal(back.theta, result.theta)
    np.testing.assert_array_equal(back.weights, result.weights)
    np.testing.assert_allclose(back.whitened_residuals, result.whitened_residuals, rtol=0, atol=0)
    assert back.names == result.names and back.options == CalibrationOptions.from_dict(doc["options"])
    ResultPublic.model_validate(doc)  # the OpenAPI schema describes what is served


def test_base_frame_result_with_validation(campaign):
    result = calibrate(campaign.session)
    validation = validate_model(result.model, result.nominal, campaign.validation, campaign.truth)
    _round_trip(result.with_validation(validation))
    measured = validate_model(result.model, result.nominal, campaign.validation)
    _round_trip(result.with_validation(measured))
    assert_same_document(_json(Validation.from_dict(_json(measured.to_dict())).to_dict()), _json(measured.to_dict()))


def test_48_parameter_result(campaign):
    _round_trip(calibrate(campaign.session, CalibrationOptions(scale_factors=True)))


def test_tracker_frame_result_and_registration():
    from tests.factors.result.test_registration import _tracker_campaign

    tracker, *_ = _tracker_campaign(31)
    result = calibrate(tracker)
    _round_trip(result)
    reg = result.registration
    back = Registration.from_dict(_json(reg.to_dict()))
    np.testing.assert_allclose(back.base_T_tracker, reg.base_T_tracker, atol=1e-9)
    np.testing.assert_allclose(back.base_T_tracker_covariance, reg.base_T_tracker_covariance, rtol=0, atol=0)


def test_session_geometry_and_options_documents(campaign):
    session = replace(campaign.session, metadata={"instrument": "tracker", "nested": {"a": [1, 2]}})
    back = Session.from_dict(_json(session.to_dict()))
    np.testing.assert_allclose(back.poses, session.poses, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.leg_lengths, session.leg_lengths)
    assert back.metadata == session.metadata and back.noise == session.noise
    model = PAPER.geometry.with_parameters(np.linspace(-1, 1, 42))
    assert _json(Geometry.from_dict(_json(model.to_dict())).to_dict()) == _json(model.to_dict())
    options = CalibrationOptions(method="huber", prior_sigma_mm=None, tukey_c=4.0)
    assert CalibrationOptions.from_dict(_json(options.model_dump(mode="json"))) == options


def test_non_finite_numbers_survive_as_null(campaign):
    result = calibrate(campaign.session)
    broken = replace(result, covariance=np.full_like(result.covariance, np.nan), variance_factor=float("nan"))
    doc = _json(broken.to_dict())
    assert doc["variance_factor"] is None and doc["covariance"][0][0] is None
    back = CalibrationResult.from_dict(doc)
    assert np.isnan(back.variance_factor) and np.all(np.isnan(back.covariance))


def test_a_result_carries_when_it_was_calibrated_in_utc_and_older_documents_read_without():
    from datetime import UTC, datetime

    p = PRESETS["paper"]
    session = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=20, seed=2).session
    before = datetime.now(UTC).replace(microsecond=0)
    result = calibrate(session)
    ran = datetime.strptime(result.calibrated_at, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=UTC)
    assert before <= ran <= datetime.now(UTC)
    doc = _json(result.to_dict())
    assert doc["calibrated_at"] == result.calibrated_at
    assert CalibrationResult.from_dict(doc).calibrated_at == result.calibrated_at
    del doc["calibrated_at"]  # a Result stored by an earlier version
    assert CalibrationResult.from_dict(doc).calibrated_at == ""
