"""Commands for hardware are checked against the declared stroke and workspace (library, CLI, REST)."""

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.limits import commanded_leg_lengths
from kinematics.rotations import poses_deg_to_rad

PAPER = PRESETS["paper"].geometry


def test_poses_outside_the_workspace_are_refused_naming_pose_axis_and_limit():
    poses = poses_deg_to_rad(np.array([[0, 0, 564.124, 0, 0, 0], [0, 0, 1564.124 - 681.124, 0, 0, 0]]))
    with pytest.raises(InputError, match=r"z is \+318\.\d+ mm from home, outside the declared workspace \+-50 mm") as e:
        commanded_leg_lengths(PAPER, poses)
    assert e.value.field == "poses[1]"
    assert commanded_leg_lengths(PAPER, poses, allow_outside_limits=True).shape == (2, 6)


def test_legs_outside_the_stroke_are_refused_and_without_limits_only_the_impossible():
    stroked = replace(PAPER, stroke_mm=[600.0, 700.0])
    pose = poses_deg_to_rad(np.array([[50, 50, 614.124, 5, 5, 5]]))
    with pytest.raises(InputError, match=r"leg \d would be .* outside its declared stroke \[600, 700\] mm"):
        commanded_leg_lengths(stroked, pose)
    free = replace(PAPER, workspace=None)
    assert commanded_leg_lengths(free, pose).shape == (1, 6)
    with pytest.raises(InputError, match="no stroke or workspace is declared"):
        commanded_leg_lengths(free, poses_deg_to_rad(np.array([[0, 0, 1564.124 + 564, 0, 0, 0]])))


def test_cli_ik_refuses_a_pose_in_metres(tmp_path):
    (tmp_path / "p.json").write_text(json.dumps({"poses": [[0, 0, 0.564, 0, 0, 0]]}))
    p = subprocess.run(
        [sys.executable, "-m", "app", "ik", "--model", "paper", "--poses", "p.json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "poses[0]" in p.stderr and "workspace" in p.stderr
