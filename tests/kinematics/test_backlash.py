"""The leg terms' kinematics (kinematics.backlash, kinematics.leg_terms): approach directions, the columns of each
term, commands (a fixed point for pitch and stroke) and their inverse."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics.backlash import APPROACHES, approach_signs, directions_for
from kinematics.errors import InputError
from kinematics.leg_terms import LegCorrection, leg_basis
from kinematics.parameters import ParameterLayout
from kinematics.simulate_leg_errors import play_commands, play_reached

BACKLASH = ParameterLayout.for_terms(False, ["backlash"])


def test_approach_signs_follow_each_legs_change_and_restart_per_session():
    legs = np.array([[1.0, 1, 1, 1, 1, 1], [2, 0, 1, 1, 1, 1], [1, 0, 3, 1, 1, 1], [5, 5, 5, 5, 5, 5]])
    d = approach_signs(legs, [np.arange(3), np.arange(3, 4)])
    np.testing.assert_array_equal(d[0], 0)  # a session's first sample: no previous command
    np.testing.assert_array_equal(d[1], [1, -1, 0, 0, 0, 0])
    np.testing.assert_array_equal(d[2], [-1, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(d[3], 0)  # the second session starts afresh


def test_sequence_directions_start_from_the_previous_commands():
    static = np.array([[10.0] * 6, [12.0] * 6])
    np.testing.assert_array_equal(directions_for(static, "sequence", np.full(6, 11.0)), [[-1] * 6, [1] * 6])
    np.testing.assert_array_equal(directions_for(static, "below"), np.ones((2, 6)))
    np.testing.assert_array_equal(directions_for(static, "above"), -np.ones((2, 6)))
    np.testing.assert_array_equal(directions_for(static, "none"), np.zeros((2, 6)))
    with pytest.raises(InputError) as exc:
        directions_for(static, "sideways")
    assert exc.value.field == "approach"


@pytest.mark.parametrize("approach", APPROACHES)
def test_the_static_commands_of_a_backlash_term_invert_its_commands(approach, rng):
    static = 600 + rng.uniform(-20, 20, (30, 6))
    k, scales = rng.uniform(-0.05, 0.05, 6), 1 + rng.uniform(-1e-3, 1e-3, 6)
    term = LegCorrection(BACKLASH, k[:, None], approach)
    commands = term.commands(static, scales)
    np.testing.assert_allclose(commands, static - directions_for(static, approach) * k / scales, atol=1e-12)
    np.testing.assert_allclose(term.static(commands, scales), static, atol=1e-12)


def test_commands_of_a_play_model_match_the_simulators_overshoot(rng):
    """A nut with a play of p leaves a leg p short after a move: k = -p, and the commands overshoot by p, the
    simulator's own inverse of the play (moves far larger than the play)."""
    play = 0.03
    lengths = 600 + rng.uniform(-20, 20, (40, 6))
    commands = LegCorrection(BACKLASH, np.full((6, 1), -play)).commands(lengths, np.ones(6))
    np.testing.assert_allclose(commands, play_commands(lengths, play), atol=1e-12)
    np.testing.assert_allclose(play_reached(commands, play), lengths, atol=1e-9)


def test_a_result_block_gives_the_terms_or_a_clear_error():
    block = {"estimates": {"backlash_mm": [0.01] * 6}}
    term = LegCorrection.from_result_block(block, "below")
    assert term.approach == "below" and "moving up" in term.note()["note"] and term.note()["terms"] == ["backlash"]
    assert LegCorrection.from_result_block(None) is None
    assert LegCorrection.from_result_block({"estimates": {}}) is None
    for bad, field in (
        ({"estimates": {"backlash_mm": [0.01] * 5}}, "leg_terms.estimates.backlash_mm"),
        ({"estimates": {"pitch_mm": [[0.01, 0.0]] * 6}}, "leg_terms.pitch_lead_mm"),
        ({"estimates": {"stroke_mm": [[0.0, 0.1]] * 6}, "stroke_range_mm": [[1, 0]] * 6}, "leg_terms.stroke_range_mm"),
    ):
        with pytest.raises(InputError) as exc:
            LegCorrection.from_result_block(bad)
        assert exc.value.field == field
    with pytest.raises(InputError) as exc:
        LegCorrection.from_result_block(block, "sequence", [600.0] * 5)
    assert exc.value.field == "previous_leg_lengths"


PITCH_STROKE = ParameterLayout.for_terms(False, ["pitch", "stroke"], 5.0, ((590.0, 610.0),) * 6)


def test_pitch_and_stroke_columns_are_the_sine_cosine_and_a_quadratic_over_the_stroke():
    legs = np.array([[600.0, 605.0, 610.0, 590.0, 601.25, 602.5]])
    B = leg_basis(PITCH_STROKE, legs)
    phase = 2 * np.pi * legs[0] / 5.0
    np.testing.assert_allclose(B[0, :, 0], np.sin(phase), atol=1e-12)
    np.testing.assert_allclose(B[0, :, 1], np.cos(phase), atol=1e-12)
    np.testing.assert_allclose(B[0, :, 2], [0.0, 0.5, 1.0, -1.0, 0.125, 0.25], atol=1e-12)
    np.testing.assert_allclose(B[0, :, 3], [0.0, 0.25, 1.0, 1.0, 0.015625, 0.0625], atol=1e-12)
    scaled = ParameterLayout.for_terms(True, ["stroke"], None, PITCH_STROKE.stroke_mm)  # ds is the linear part
    np.testing.assert_allclose(leg_basis(scaled, legs)[0, :, 0], B[0, :, 3], atol=1e-12)


def test_pitch_and_stroke_commands_are_the_fixed_point_and_their_static_inverts_them(rng):
    """l = static - B(l) c / s to a nanometre, though B is evaluated at the command, not at static."""
    static = 600 + rng.uniform(-10, 10, (30, 6))
    c = np.c_[rng.uniform(-0.03, 0.03, (6, 2)), rng.uniform(-0.15, 0.15, (6, 2))]
    scales = 1 + rng.uniform(-1e-3, 1e-3, 6)
    term = LegCorrection(PITCH_STROKE, c)
    commands = term.commands(static, scales)
    fixed = static - np.einsum("nij,ij->ni", leg_basis(PITCH_STROKE, commands), c) / scales
    np.testing.assert_allclose(commands, fixed, atol=1e-9)
    np.testing.assert_allclose(term.static(commands, scales), static, atol=1e-9)
    assert np.max(np.abs(commands - static)) > 0.02  # the terms moved the commands
