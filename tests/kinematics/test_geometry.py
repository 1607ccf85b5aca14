import numpy as np
import pytest

from kinematics.errors import InputError
from kinematics.geometry import N_PARAMS, PARAMETER_NAMES, Geometry, get_preset
from kinematics.inverse import leg_lengths


def test_home_leg_lengths_of_paper_preset(paper):
    lengths = leg_lengths(paper.geometry, paper.geometry.home_pose)
    # legs 1, 2, 4, 5 ~657.50 mm and legs 3, 6 ~657.56 mm (Table 1 geometry)
    np.testing.assert_allclose(lengths, [657.5005, 657.5005, 657.5613, 657.5004, 657.5004, 657.5613], atol=1e-3)


def test_parameter_names_follow_spec_order():
    assert len(PARAMETER_NAMES) == N_PARAMS == 42
    assert PARAMETER_NAMES[:7] == ("dp1x", "dp1y", "dp1z", "dl1", "db1x", "db1y", "db1z")
    assert PARAMETER_NAMES[-1] == "db6z"


def test_with_parameters_and_back(paper, rng):
    theta = rng.uniform(-1, 1, N_PARAMS)
    calibrated = paper.geometry.with_parameters(theta)
    np.testing.assert_allclose(calibrated.parameters_relative_to(paper.geometry), theta, atol=1e-12)
    assert calibrated.platform_joints[0, 0] == pytest.approx(paper.geometry.platform_joints[0, 0] + theta[0])
    assert calibrated.length_offsets[1] == pytest.approx(theta[7 + 3])
    assert calibrated.base_joints[5, 2] == pytest.approx(theta[41])


def test_leg_offset_shortens_commanded_length(paper):
    theta = np.zeros(N_PARAMS)
    theta[3] = 0.5  # dl1: |L_1| = l_1 + dl_1
    before = leg_lengths(paper.geometry, paper.geometry.home_pose)
    after = leg_lengths(paper.geometry.with_parameters(theta), paper.geometry.home_pose)
    assert after[0] == pytest.approx(before[0] - 0.5)
    np.testing.assert_allclose(after[1:], before[1:])


def test_geometry_document_round_trip(paper):
    doc = paper.geometry.to_dict()
    again = Geometry.from_dict(doc)
    np.testing.assert_array_equal(again.platform_joints, paper.geometry.platform_joints)
    assert Geometry.from_dict("paper").home_height == 564.124
    assert Geometry.from_dict({"preset": "paper"}).home_height == 564.124


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"platform_joints": [[0, 0, 0]] * 5, "base_joints": [[0, 0, 0]] * 6}, "geometry.platform_joints"),
        ({"platform_joints": [[0, 0, 0]] * 6, "base_joints": [[0, 0, float("nan")]] * 6}, "geometry.base_joints"),
        ({"platform_joints": [[0, 0, 0]] * 6}, "geometry.base_joints"),
        ({"platform_joints": [[0, 0, 0]] * 6, "base_joints": [[0, 0, 0]] * 6, "colour": 1}, "geometry"),
        ({"preset": "nope"}, "geometry.preset"),
        ("nope", "geometry"),
        (42, "geometry"),
    ],
)
def test_bad_geometry_names_the_field(doc, field):
    with pytest.raises(InputError) as info:
        Geometry.from_dict(doc)
    assert info.value.field == field


def test_unknown_preset_lists_known():
    with pytest.raises(InputError, match="paper"):
        get_preset("hexapod-9000")
