"""Held-out evidence (factors.accuracy.held_out): does a held-out session support the predicted accuracy?

Seeded paper-preset campaigns (50 calibration, 30 held-out samples); the rates over many seeds are in
BENCHMARKS.md "held-out evidence" (``subcal bench heldout``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.services import use_cases
from factors.accuracy.held_out import HeldOutEvidence, error_covariances, held_out_evidence
from factors.options import CalibrationOptions
from factors.result.schema import ValidationPublic
from factors.result.validation import Validation
from factors.solve.pipeline import calibrate
from kinematics.forward import forward_kinematics
from kinematics.geometry import PRESETS
from kinematics.session import Noise
from kinematics.simulate import noise_for_level, simulate_campaign

PAPER = PRESETS["paper"]
MID = noise_for_level("mid")
SPOILED = np.array([3, 8, 14, 21, 27])


def _campaign(seed: int = 3, true_factor: float = 1.0):
    true_noise = Noise(MID.position_mm * true_factor, MID.orientation_deg * true_factor)
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, true_noise, 50, 30, seed=seed, impulse_probability=0.0)
    return replace(c.session, noise=MID), replace(c.validation, noise=MID)


def _spoil(session, rows=SPOILED, mm=0.5, seed=0):
    step = np.random.default_rng(seed).normal(size=(rows.size, 3))
    poses = session.poses.copy()
    poses[rows, :3] += mm * step / np.linalg.norm(step, axis=1)[:, None]
    return replace(session, poses=poses)


@pytest.fixture(scope="module")
def calibrated():
    session, held_out = _campaign()
    return calibrate(session), held_out


def test_clean_held_out_data_support_the_predicted_accuracy(calibrated):
    result, held_out = calibrated
    e = use_cases.validate(result, held_out).evidence
    assert e.supported is True and e.outlier_samples == ()
    assert 0.7 < e.observed_position_mm / e.expected_position_mm < 1.3
    assert "support the predicted accuracy" in e.statement and "NOT" not in e.statement


def test_spoiled_held_out_readings_are_named_and_the_claim_not_supported(calibrated):
    result, held_out = calibrated
    e = use_cases.validate(result, _spoil(held_out)).evidence
    assert e.supported is False and e.p_value < e.level
    assert e.outlier_samples == tuple(SPOILED.tolist())
    assert e.supported_without_outliers is True
    assert "do NOT support the predicted accuracy" in e.statement and "samples 3, 8, 14, 21, 27" in e.statement


def test_a_prediction_made_on_a_noise_too_small_is_not_supported():
    session, held_out = _campaign(seed=4, true_factor=2.0)
    kept = calibrate(session, CalibrationOptions(estimate_noise=False))  # keeps the declared, half the true noise
    e = use_cases.validate(kept, held_out).evidence
    assert e.supported is False
    assert len(e.outlier_samples) <= 2  # the claim fails as a whole: the poses are not named one by one
    learned = use_cases.validate(calibrate(session), held_out).evidence
    assert learned.supported is True


def test_without_a_prediction_the_figures_are_given_without_a_verdict(calibrated):
    result, held_out = calibrated
    e = held_out_evidence(result.model, held_out.leg_lengths, held_out.poses, MID, None, None)
    assert e.supported is None and e.supported_without_outliers is None
    assert "no predicted accuracy to test" in e.statement


def test_error_covariance_adds_the_leg_noise_through_the_inverse_jacobian():
    """With leg noise the FK error covariance is S_pose + s_leg^2 J^-1 J^-T: checked by sampling the FK."""
    poses = PAPER.geometry.home_pose[None, :]
    noise = Noise(0.01, 0.001, 0.02)
    C = error_covariances(PAPER.geometry, poses, noise, 0.0, 0.0)[0]
    rng = np.random.default_rng(0)
    from kinematics.inverse import leg_lengths

    legs = leg_lengths(PAPER.geometry, poses)[0]
    draws = legs + noise.leg_length_mm * rng.normal(size=(4000, 6))
    fk = forward_kinematics(PAPER.geometry, draws, initial=np.repeat(poses, 4000, axis=0))
    sampled = np.cov((fk.poses - poses).T) + np.diag(
        np.r_[np.full(3, noise.position_mm**2), np.full(3, np.deg2rad(noise.orientation_deg) ** 2)]
    )
    assert np.allclose(np.diag(C), np.diag(sampled), rtol=0.1)


def test_evidence_round_trips_through_the_document_and_the_public_schema(calibrated):
    result, held_out = calibrated
    v = use_cases.validate(result, _spoil(held_out))
    doc = v.to_dict()
    back = Validation.from_dict(doc)
    assert back.evidence == v.evidence
    assert isinstance(back.evidence, HeldOutEvidence)
    public = ValidationPublic.model_validate(doc)
    assert public.evidence.outlier_samples == list(SPOILED)


def test_report_and_cli_say_when_held_out_data_do_not_support_the_claim(calibrated):
    from app.cli.output import validation_summary
    from app.web.report import render_report

    result, held_out = calibrated
    v = use_cases.validate(result, _spoil(held_out))
    html = render_report(result.with_validation(v))
    assert "No warnings" not in html
    assert "the held-out data do NOT support the predicted accuracy" in html
    assert "the held-out samples disagree" in html
    assert "do NOT support" in validation_summary(v)
    clean = render_report(result.with_validation(use_cases.validate(result, held_out)))
    assert "the held-out samples disagree" not in clean
