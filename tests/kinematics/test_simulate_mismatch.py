"""The mismatch simulator's actuator errors and bumped tracker (kinematics/simulate_mismatch.py): its commands
put the true machine where the session says, and each effect is the size it is declared at (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.simulate import noise_for_level, simulate_campaign
from kinematics.simulate_leg_errors import (
    LEG_ERROR_KINDS,
    ActuatorError,
    parse_actuator_errors,
    stroke_range,
    with_leg_error,
)
from kinematics.simulate_mismatch import draw_truth

PAPER = PRESETS["paper"]
AT = np.array([[45.0, 5.0]])


def _poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return PAPER.geometry.home_pose + np.c_[rng.uniform(-20, 20, (n, 3)), np.deg2rad(rng.uniform(-2, 2, (n, 3)))]


def _largest_u_power(commands: np.ndarray, stroke: np.ndarray | None, power: int) -> float:
    """The largest ``|u|^power`` of the commands mapped to -1..1 over ``stroke`` (6, 2) mm (1 without one)."""
    if stroke is None:
        return 1.0
    return float(np.max(np.abs((commands - stroke.mean(axis=1)) / (0.5 * (stroke[:, 1] - stroke[:, 0]))) ** power))


@pytest.mark.parametrize("kind", LEG_ERROR_KINDS)
def test_the_commands_of_an_actuator_error_reach_the_poses_they_were_made_for(kind):
    """c + e(c) is the ideal actuator's command (the fixed point to well below a nanometre), the true machine
    reaches the pose with it, and the error is there at its declared size (the stroke error over the nominal's
    legs at the workspace's corners: one range for every command set)."""
    if kind in ("stroke", "stroke-cubic"):
        truth = draw_truth(PAPER.geometry, kind, 3)
        assert truth.stroke_mm is not None and np.all(truth.stroke_mm[:, 1] - truth.stroke_mm[:, 0] > 50.0)
    truth = draw_truth(PAPER.geometry, kind, 3)
    poses = _poses(40, 3)
    conditions = np.repeat(AT, 40, axis=0)
    commands = truth.commands(poses, conditions, 0)
    ideal = truth.terms.commands_from_static(truth.geometry, leg_lengths(truth.geometry, poses), conditions)
    e = truth.actuator_errors(commands)
    assert np.max(np.abs(commands + e - ideal)) < 1e-9
    reached = truth.reached(commands, conditions, poses, 0)
    assert np.max(np.abs(reached[:, :3] - poses[:, :3])) < 1e-6  # mm
    bound = {  # mm: the largest error each kind can add on these commands
        "backlash": truth.size,
        "pitch": truth.size,
        "stroke": truth.size * _largest_u_power(commands, truth.stroke_mm, 2),
        "stroke-cubic": truth.size * _largest_u_power(commands, truth.stroke_mm, 3),
        "scale": truth.size * commands[:, 0].max(),
        "warming": 1.2e-5 * truth.size * (commands + truth.geometry.length_offsets).max(),
    }[kind]
    assert 0.5 * bound < np.max(np.abs(e)) <= bound * (1 + 1e-9)


def test_backlash_is_a_play_each_leg_takes_up_in_the_direction_it_moves():
    truth = draw_truth(PAPER.geometry, "backlash", 4)
    poses = _poses(30, 4)
    conditions = np.repeat(AT, 30, axis=0)
    commands = truth.commands(poses, conditions, 0)
    physical = commands + truth.actuator_errors(commands)
    assert np.allclose(commands[1:] - physical[1:], truth.size * np.sign(np.diff(physical, axis=0)))
    assert np.all(physical[0] == commands[0])  # the first command: the play taken as zero
    # a move smaller than the play does not move the leg at all
    small = np.vstack([commands[:1], commands[:1] + 0.5 * truth.size])
    moved = small + truth.actuator_errors(small)
    assert np.array_equal(moved[1], moved[0])


def test_a_bumped_tracker_moves_the_second_half_of_the_readings_by_its_size():
    truth = draw_truth(PAPER.geometry, "tracker_bump", 5)
    poses = _poses(20, 5)
    measured = truth.measured(poses, 0)
    assert np.array_equal(measured[:10], poses[:10])
    moved = measured[10:, :3] - poses[10:, :3]
    assert np.allclose(np.linalg.norm(moved, axis=1), truth.size) and np.allclose(moved, moved[0])


def test_a_truth_files_actuator_errors_are_read_and_checked():
    errors = parse_actuator_errors([{"kind": "scale", "size": 4e-4, "leg": 3}, {"kind": "pitch", "size": 0.02}])
    assert errors[0].leg == 2 and errors[1].lead_mm == 5.0 and errors[0].to_dict()["leg"] == 3
    for doc, field, says in (
        ({"kind": "backlsh", "size": 0.03}, "actuator_errors[0].kind", "expected one of backlash"),
        ({"kind": "backlash"}, "actuator_errors[0].size", "finite number (mm)"),
        ({"kind": "scale", "size": 4e-4, "leg": 7}, "actuator_errors[0].leg", "leg number 1-6"),
        ({"kind": "pitch", "size": 0.03, "lead_mm": 0}, "actuator_errors[0].lead_mm", "positive (mm)"),
        ({"kind": "warming", "size": 3, "sizes": 1}, "actuator_errors[0]", "sizes"),
    ):
        with pytest.raises(InputError) as exc:
            parse_actuator_errors([doc])
        assert exc.value.field == field and says in exc.value.message, (exc.value.field, exc.value.message)


def test_warming_at_a_rate_does_not_depend_on_how_many_commands_follow():
    """A campaign sends its commands a batch at a time: with ``over_commands`` a command's warming is the same
    whether it is the last of 20 or of 200 commands; the legs warm fully after ``over_commands`` and stay."""
    (error,) = parse_actuator_errors([{"kind": "warming", "size": 3.0}])
    assert error.over_commands == 100
    commands = np.full((200, 6), 650.0)
    early, late = error.error(commands[:20], PAPER.geometry), error.error(commands, PAPER.geometry)
    assert np.array_equal(early, late[:20])
    full = 1.2e-5 * 3.0 * (650.0 + PAPER.geometry.length_offsets)
    assert np.allclose(late[100:], full) and np.allclose(late[50], 0.5 * full)


def test_a_stroke_error_curves_over_one_range_for_the_calibration_and_for_other_commands():
    """``with_leg_error`` and a later command set of the same machine see one curve: the declared stroke when
    there is one, else the range ``stroke_range`` takes from the calibration's legs (not each set's own)."""
    large = PRESETS["large-stroke"].geometry
    legs = np.full((3, 6), 650.0) + np.array([[0.0], [135.0], [270.0]])  # the stroke's ends and middle
    error = ActuatorError(kind="stroke", size=0.15)
    np.testing.assert_allclose(error.error(legs, large, stroke_range(large, legs[1:2]))[:, 0], [0.15, 0.0, 0.15])
    calibration = np.full((4, 6), 700.0) + np.arange(4.0)[:, None] * 10.0  # 700..730 mm, no declared stroke
    stroke = stroke_range(PAPER.geometry, calibration)
    later = np.full((2, 6), 715.0) + np.array([[0.0], [5.0]])  # inside the calibration's range
    np.testing.assert_allclose(error.error(later, PAPER.geometry, stroke)[:, 0], [0.0, 0.15 * (5 / 15) ** 2])
    session = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=20, seed=1).session
    reported = with_leg_error(session, "stroke", 0.15, stroke=stroke)
    expected = error.error(session.leg_lengths, PAPER.geometry, stroke)
    np.testing.assert_allclose(session.leg_lengths - reported.leg_lengths, expected)


def test_a_stroke_errors_machine_is_one_machine_whatever_commands_are_sent():
    """``ActuatorError.physical`` without a declared stroke curves over the nominal's legs at the workspace's
    corners (``workspace_stroke``): a command's physical length is the same in a set of 5 commands as in 40."""
    from kinematics.simulate_leg_errors import workspace_stroke

    error = ActuatorError(kind="stroke", size=0.15)
    commands = leg_lengths(PAPER.geometry, _poses(40, 5))
    few, many = error.physical(commands[:5], PAPER.geometry), error.physical(commands, PAPER.geometry)
    np.testing.assert_allclose(few, many[:5], atol=1e-12)
    np.testing.assert_allclose(many - commands, error.error(commands, PAPER.geometry, workspace_stroke(PAPER.geometry)))
