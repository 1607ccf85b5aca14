"""The backlash leg term's kinematics (kinematics.backlash): approach directions, commands, their inverse."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics.backlash import (
    APPROACHES,
    Backlash,
    approach_signs,
    backlash_commands,
    directions_for,
    static_from_backlash,
)
from kinematics.errors import InputError
from kinematics.simulate_leg_errors import play_commands, play_reached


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
def test_static_from_backlash_inverts_backlash_commands(approach, rng):
    static = 600 + rng.uniform(-20, 20, (30, 6))
    k, scales = rng.uniform(-0.05, 0.05, 6), 1 + rng.uniform(-1e-3, 1e-3, 6)
    commands = backlash_commands(static, k, scales, approach)
    np.testing.assert_allclose(static_from_backlash(commands, k, scales, approach), static, atol=1e-12)


def test_commands_of_a_play_model_match_the_simulators_overshoot(rng):
    """A nut with a play of p leaves a leg p short after a move: k = -p, and the commands overshoot by p, the
    simulator's own inverse of the play (moves far larger than the play)."""
    play = 0.03
    lengths = 600 + rng.uniform(-20, 20, (40, 6))
    commands = backlash_commands(lengths, np.full(6, -play), np.ones(6))
    np.testing.assert_allclose(commands, play_commands(lengths, play), atol=1e-12)
    np.testing.assert_allclose(play_reached(commands, play), lengths, atol=1e-9)


def test_a_result_block_gives_the_term_or_a_clear_error():
    block = {"estimates": {"backlash_mm": [0.01] * 6}}
    term = Backlash.from_result_block(block, "below")
    assert term.approach == "below" and "moving up" in term.note()["note"]
    assert Backlash.from_result_block(None) is None and Backlash.from_result_block({"estimates": {}}) is None
    with pytest.raises(InputError) as exc:
        Backlash.from_result_block({"estimates": {"backlash_mm": [0.01] * 5}})
    assert exc.value.field == "leg_terms.estimates.backlash_mm"
    with pytest.raises(InputError) as exc:
        Backlash.from_result_block(block, "sequence", [600.0] * 5)
    assert exc.value.field == "previous_leg_lengths"


def test_the_cli_spells_the_same_approaches():
    from app.cli import parser

    assert parser.APPROACHES == APPROACHES and parser.DEFAULT_APPROACH == "sequence"
