import copy

import numpy as np
import pytest

from kinematics.errors import InputError
from kinematics.session import Session
from kinematics.simulate import noise_for_level, simulate_campaign


@pytest.fixture
def session_doc(paper):
    c = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=10, seed=0)
    return c.session.to_dict()


def test_round_trip(session_doc):
    s = Session.from_dict(session_doc)
    again = Session.from_dict(s.to_dict())
    np.testing.assert_allclose(again.poses, s.poses, atol=1e-15)
    assert s.n_samples == 10


def _mutated(doc, fn):
    doc = copy.deepcopy(doc)
    fn(doc)
    return doc


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["samples"][3].update(leg_lengths=[1, 2, 3]), "samples[3].leg_lengths"),
        (lambda d: d["samples"][4]["pose"].__setitem__(2, float("nan")), "samples[4].pose"),
        (lambda d: d["samples"][5].update(extra=1), "samples[5]"),
        (lambda d: d["samples"][6].pop("pose"), "samples[6].pose"),
        (lambda d: d["samples"][1]["leg_lengths"].__setitem__(0, "long"), "samples[1].leg_lengths[0]"),
        (lambda d: d["samples"][2]["leg_lengths"].__setitem__(0, -5.0), "samples[2].leg_lengths"),
        (lambda d: d["noise"].update(position_mm=0.0), "noise.position_mm"),
        (lambda d: d["noise"].update(orientation_deg=-1.0), "noise.orientation_deg"),
        (lambda d: d["noise"].pop("position_mm"), "noise.position_mm"),
        (lambda d: d.update(samples=[]), "samples"),
        (lambda d: d.update(colour="red"), ""),
        (lambda d: d.pop("noise"), "noise"),
    ],
)
def test_bad_sessions_name_field_and_sample(session_doc, mutate, field):
    with pytest.raises(InputError) as info:
        Session.from_dict(_mutated(session_doc, mutate))
    assert info.value.field == field


def test_quaternion_and_rotation_pose_forms(session_doc):
    from scipy.spatial.transform import Rotation

    pose = session_doc["samples"][0]["pose"]
    R = Rotation.from_euler("ZYX", pose[3:][::-1], degrees=True)
    x, y, z, w = R.as_quat()
    alt = _mutated(
        session_doc,
        lambda d: d["samples"][0].update(pose={"position": pose[:3], "quaternion": {"x": x, "y": y, "z": z, "w": w}}),
    )
    alt = _mutated(
        alt,
        lambda d: d["samples"][1].update(
            pose={
                "position": d["samples"][1]["pose"][:3],
                "rotation": Rotation.from_euler("ZYX", d["samples"][1]["pose"][3:][::-1], degrees=True)
                .as_matrix()
                .tolist(),
            }
        ),
    )
    a, b = Session.from_dict(session_doc), Session.from_dict(alt)
    np.testing.assert_allclose(a.poses[:2], b.poses[:2], atol=1e-12)


def test_non_unit_quaternion_rejected(session_doc):
    doc = _mutated(
        session_doc,
        lambda d: d["samples"][2].update(
            pose={"position": [0, 0, 564], "quaternion": {"x": 0, "y": 0, "z": 0, "w": 2}}
        ),
    )
    with pytest.raises(InputError, match="unit quaternion") as info:
        Session.from_dict(doc)
    assert info.value.field == "samples[2].pose.quaternion"


def test_sample_limit(session_doc):
    with pytest.raises(InputError, match="limit of 5"):
        Session.from_dict(session_doc, max_samples=5)


def test_encoder_units_are_converted(session_doc):
    s = Session.from_dict(session_doc)
    scale = [0.005, 0.005, 0.004, 0.005, 0.005, 0.004]  # mm per count
    zero = [400.0] * 6
    counts = [
        [(l - z) / k for l, z, k in zip(smp["leg_lengths"], zero, scale, strict=True)] for smp in session_doc["samples"]
    ]
    doc = copy.deepcopy(session_doc)
    doc["legs"] = {"unit": "count", "scale_mm_per_unit": scale, "zero_mm": zero}
    for smp, c in zip(doc["samples"], counts, strict=True):
        smp["leg_lengths"] = c
    np.testing.assert_allclose(Session.from_dict(doc).leg_lengths, s.leg_lengths, atol=1e-9)


@pytest.mark.parametrize(
    ("legs", "field"),
    [
        ({"unit": "furlong"}, "legs.unit"),
        ({"unit": "rev"}, "legs.scale_mm_per_unit"),
        ({"unit": "rev", "scale_mm_per_unit": [1, 2, 3]}, "legs.scale_mm_per_unit"),
        ({"unit": "mm", "offset": 1}, "legs"),
    ],
)
def test_bad_legs_blocks(session_doc, legs, field):
    doc = dict(session_doc, legs=legs)
    with pytest.raises(InputError) as info:
        Session.from_dict(doc)
    assert info.value.field == field


def test_unknown_frame_is_refused_clearly(session_doc):
    with pytest.raises(InputError, match="unknown frame") as info:
        Session.from_dict(dict(session_doc, frame="camera"))
    assert info.value.field == "frame"
