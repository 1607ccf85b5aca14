import numpy as np
import pytest

from factors.drift.compare import Z_SIGNIFICANT, compare
from factors.drift.schema import DriftDocument
from factors.solve.pipeline import calibrate
from kinematics.errors import InputError
from kinematics.simulate import noise_for_level, simulate_campaign


def _result(paper, truth_theta, seed):
    from dataclasses import replace

    c = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), seed=seed, impulse_probability=0.0)
    # re-target the campaign to a chosen true machine: same poses, legs of that machine
    from kinematics.inverse import leg_lengths

    truth = paper.geometry.with_parameters(truth_theta)
    session = replace(c.session, leg_lengths=leg_lengths(truth, c.calibration_poses))
    return calibrate(session)


def test_same_machine_twice_has_no_drift_within_its_sampling_error(paper):
    theta = np.random.default_rng(0).uniform(-1, 1, 42)
    d2 = []
    for k in range(12):
        r = compare(_result(paper, theta, 100 + k), _result(paper, theta, 200 + k)).to_dict()
        d2.append(r["mahalanobis_squared"])
        assert r["dof"] == 42
    # chi2(42) per pair: mean 42, standard error sqrt(84 / 12) = 2.6
    assert abs(np.mean(d2) - 42) < 3 * np.sqrt(84 / 12)


def test_a_slipped_encoder_is_found_by_the_joint_test(paper):
    theta = np.random.default_rng(1).uniform(-1, 1, 42)
    moved = theta.copy()
    moved[3] += 0.2  # dl1 by 0.2 mm: dl1 alone has a std of ~1 mm (confounded with db1z) ...
    r = compare(_result(paper, theta, 300), _result(paper, moved, 301)).to_dict()
    DriftDocument.model_validate(r)  # the writer and the schema name the same fields (unknown ones refused)
    assert r["changed"] and r["p_value"] < 1e-6  # ... but the 42-D test sees it at once
    dl1 = next(p for p in r["parameters"] if p["name"] == "dl1")
    assert abs(dl1["difference"] - 0.2) < 3 * dl1["std"]


def test_a_moved_joint_is_named(paper):
    theta = np.random.default_rng(2).uniform(-1, 1, 42)
    moved = theta.copy()
    moved[7] += 0.5  # dp2x, one of the best-determined parameters (std ~0.07 mm)
    r = compare(_result(paper, theta, 310), _result(paper, moved, 311)).to_dict()
    assert r["changed"] and "dp2x" in r["significant"]
    dp2x = next(p for p in r["parameters"] if p["name"] == "dp2x")
    assert abs(dp2x["z"]) > Z_SIGNIFICANT and abs(dp2x["difference"] - 0.5) < 3 * dp2x["std"]


def test_different_nominals_are_refused(paper):
    from dataclasses import replace

    from factors.result.document import CalibrationResult

    a = _result(paper, np.zeros(42), 400)
    b = replace(a, nominal=paper.geometry.with_parameters(np.full(42, 0.5)))
    with pytest.raises(InputError, match="different nominal"):
        compare(a, b)
    with pytest.raises(InputError, match="not a calibration Result"):
        compare(CalibrationResult.from_dict({"x": 1}), a)


def test_a_slipped_leg_3_encoder_is_attributed_to_leg_3(paper):
    theta = np.random.default_rng(4).uniform(-1, 1, 42)
    moved = theta.copy()
    moved[2 * 7 + 3] += 0.2  # dl3
    d = compare(_result(paper, theta, 320), _result(paper, moved, 321)).to_dict()
    assert d["changed"] and d["attribution"]["leg"] == 3 and d["attribution"]["explains"], d["attribution"]
    assert abs(d["attribution"]["change"]["dl3"] - 0.2) < 3 * d["attribution"]["std"]["dl3"]
    assert d["command_change"]["position_mm"]["mean"] > 3 * d["command_change"]["position_mm"]["noise_mean"]
    same = compare(_result(paper, theta, 330), _result(paper, theta, 331)).to_dict()
    assert not same["attribution"]["explains"] or not same["changed"]


def _with_accuracy(result, **changes):
    from dataclasses import replace

    return replace(result, accuracy=replace(result.accuracy, **changes))


def test_an_inadequate_calibration_gives_cannot_tell_never_changed(paper):
    """factors/drift/compare.py: a slipped encoder between two calibrations is "changed" only when both models
    describe their data; with either inadequate the answer is "cannot tell", naming why."""
    theta = np.random.default_rng(1).uniform(-1, 1, 42)
    moved = theta.copy()
    moved[3] += 0.2
    a, b = _result(paper, theta, 300), _result(paper, moved, 301)
    assert compare(a, b).changed
    reason = "held-out data disagree with the prediction (p = 1e-6): an effect the model does not describe"
    bad = _with_accuracy(b, model_adequate=False, reasons=(reason,))
    r = compare(a, bad).to_dict()
    DriftDocument.model_validate(r)
    assert r["cannot_tell"] and not r["changed"] and r["significant_change"]
    assert r["verdict"].startswith("cannot tell: calibration B's model does not describe its data (held-out data")
    assert compare(bad, a).to_dict()["cannot_tell_reasons"][0].startswith("calibration A's model")


def test_the_practical_threshold_is_the_accuracy_blocks_figure_with_its_model_error(paper):
    """A calibration whose checks revealed model error (predicted 2x the covariance figure) widens both the
    comparison's covariance and its threshold, and the answer says so."""
    theta = np.random.default_rng(3).uniform(-1, 1, 42)
    a, b = _result(paper, theta, 320), _result(paper, theta, 321)
    plain = compare(a, b)
    cov = b.accuracy.covariance_position_mm
    widened = compare(a, _with_accuracy(b, predicted_position_mm=2 * cov))
    assert widened.threshold["position_mm"] > 1.5 * plain.threshold["position_mm"]
    assert "widened 1.00x, 2.00x by the model error" in widened.threshold["basis"]
    assert widened.mahalanobis_squared < plain.mahalanobis_squared  # the difference's covariance carries it too
    assert "no model error revealed" in plain.threshold["basis"] or "widened" in plain.threshold["basis"]
