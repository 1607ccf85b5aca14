"""Leg-space structure tests (factors.accuracy.leg_space_tests): actuator errors that look like noise are named, with
the leg, on seeded machines that have them (kinematics.simulate_leg_errors), and stay quiet on control data."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from factors.accuracy.adequacy import flag, model_error
from factors.accuracy.leg_space_tests import pitch_columns
from factors.accuracy.structure_tests import StructureTest, leg_columns, score_test
from factors.options import CalibrationOptions
from factors.solve import pipeline
from factors.thresholds import PITCH_LEADS_MM
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign
from kinematics.simulate_leg_errors import with_leg_error

PAPER = PRESETS["paper"]
LEG_TESTS = {"backlash", "screw_pitch", "stroke_nonlinearity", "encoder_scale", "legs_warming"}


def _session(seed: int, n: int = 50):
    return simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=n, seed=seed).session


def _significant(result) -> dict[str, dict]:
    return {t["name"]: t for t in result.accuracy.tests if t["significant"]}


def test_control_data_rarely_fire_a_leg_space_test():
    # five tests in a family of about eight at level 0.01: about 0.6 % of control trials expected to fire one
    fired = sum(bool(LEG_TESTS & set(_significant(pipeline.calibrate(_session(seed))))) for seed in range(40))
    assert fired <= 2, fired


@pytest.mark.parametrize(
    ("kind", "size", "kwargs", "name", "leg"),
    [
        ("backlash", 0.03, {}, "backlash", None),
        ("pitch", 0.03, {"lead_mm": 5.0}, "screw_pitch", None),
        ("stroke", 0.15, {}, "stroke_nonlinearity", None),
        ("scale", 4e-4, {"leg": 2}, "encoder_scale", 3),
        # warming legs grow nearly alike, in this geometry almost a platform drift along z: named, not told apart
        ("warming", 6.0, {}, "legs_warming", None),
    ],
)
def test_an_actuator_error_is_named_by_its_test(kind, size, kwargs, name, leg):
    for seed in range(3):
        result = pipeline.calibrate(with_leg_error(_session(seed), kind, size, seed=seed, **kwargs))
        fired = _significant(result)
        assert name in fired, (seed, [(t["name"], t["p_value"]) for t in result.accuracy.tests])
        assert result.accuracy.model_adequate is False
        assert any(fired[name]["effect"] in reason for reason in result.accuracy.reasons)
        if leg is not None:  # the one leg with the error is the one named
            assert f"largest on leg {leg}:" in fired[name]["effect"]
    if kind == "pitch":
        assert "at a lead of 5 mm" in fired[name]["effect"]


def test_the_pitch_test_counts_its_grid_of_leads():
    session = with_leg_error(_session(4), "pitch", 0.02, lead_mm=4.0, seed=4)
    options = CalibrationOptions()
    result, fit = pipeline._calibrate(session, options, (), [])
    lin = fit.linearize(result.variance_factor)
    per_lead = [score_test(lin, "screw_pitch", leg_columns(lin, pitch_columns(lin, lead)), effect="") for lead in
                PITCH_LEADS_MM]  # fmt: skip
    reported = next(t for t in pipeline.with_accuracy(result, fit).accuracy.tests
                    if t["name"] == "screw_pitch")  # fmt: skip
    smallest = min(t.p_value for t in per_lead)
    assert reported["p_value"] == pytest.approx(min(1.0, smallest * len(PITCH_LEADS_MM)), rel=1e-12)
    assert per_lead[PITCH_LEADS_MM.index(4.0)].p_value == smallest


@pytest.mark.parametrize("lead", [3.0, 7.0])
def test_a_declared_lead_is_tested_and_one_off_the_grid_is_found_only_when_declared(lead):
    # a pitch error at a 3 mm lead (on the grid of standard leads) or 7 mm (off it): found with the lead declared
    # (options.pitch_lead_mm, the test at that lead alone); without, only the one on the grid is found
    for seed in range(2):
        session = with_leg_error(_session(seed), "pitch", 0.03, lead_mm=lead, seed=seed)
        declared = _significant(pipeline.calibrate(session, CalibrationOptions(pitch_lead_mm=lead)))
        assert f"at a lead of {lead:g} mm (the declared lead)" in declared["screw_pitch"]["effect"]
        grid = _significant(pipeline.calibrate(session))
        assert ("screw_pitch" in grid) == (lead in PITCH_LEADS_MM), grid.keys()


def test_the_scale_test_is_not_run_when_the_model_has_scale_factors():
    result = pipeline.calibrate(_session(5), CalibrationOptions(scale_factors=True))
    names = {t["name"] for t in result.accuracy.tests}
    assert "encoder_scale" not in names and {"backlash", "screw_pitch", "stroke_nonlinearity"} <= names


@pytest.mark.parametrize("axis", [0, 2])
def test_a_drifting_instrument_is_never_called_warming_legs_alone(axis):
    # the tracker drifting 0.05 mm along x (or z) through the session moves the pose, not each leg by its length:
    # the warming test may fire (a z drift grows the legs nearly alike) but never says the warming explains it
    drifting = 0
    for seed in range(4):
        session = _session(seed)
        poses = session.poses.copy()
        poses[:, axis] += np.linspace(0.0, 0.05, session.n_samples)
        fired = _significant(pipeline.calibrate(replace(session, poses=poses)))
        if "legs_warming" in fired:
            assert "the warming explains it" not in fired["legs_warming"]["effect"], fired["legs_warming"]
        drifting += "sample_order_trend" in fired
    assert drifting >= 3


def test_warming_legs_are_not_read_as_a_drift_alone():
    # legs warming 6 K: the drift test may fire too, but the warming test is never out-explained by a drift, and
    # its sentence gives both p-values of the two tested beyond each other
    for seed in range(3):
        result = pipeline.calibrate(with_leg_error(_session(seed), "warming", 6.0, seed=seed))
        warming = next(t for t in result.accuracy.tests if t["name"] == "legs_warming")
        assert "a pose drift explains it, the warming adds nothing" not in warming["effect"]
        assert "the warming beyond a drift: p = " in warming["effect"]


def _test(name: str, p: float, explained_ms: float, **fields) -> StructureTest:
    return StructureTest(name=name, effect="", statistic=1.0, dof=1, p_value=p, explained_position_ms=explained_ms,
                         explained_orientation_ms=0.0, **fields)  # fmt: skip


def test_a_test_another_explains_is_not_significant_and_one_alike_counts_the_larger_reading():
    # factors.accuracy.adequacy.flag and model_error: an out-explained warming test never fires; one not told
    # apart from its rival widens the prediction by the larger of the two model errors (mm^2)
    out = flag([_test("legs_warming", 1e-9, 4e-4, explained_by="autocorrelation"), _test("autocorrelation", 0.5, 1e-4)])
    assert [t.significant for t in out] == [False, False]
    alike = flag([_test("legs_warming", 1e-9, 1e-4, alike="autocorrelation"), _test("autocorrelation", 0.5, 9e-4)])
    assert alike[0].significant and not alike[1].significant
    assert model_error(None, alike, None, 42) == pytest.approx((9e-4, 0.0), rel=1e-12)
    alone = [replace(alike[0], alike=None), alike[1]]
    assert model_error(None, alone, None, 42) == pytest.approx((1e-4, 0.0), rel=1e-12)
