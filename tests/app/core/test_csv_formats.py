"""CSV import: the plain header, quaternion angles, and a tracker export with its own headers."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.core.formats import csv_delimiter, parse_column_map, parse_csv_session
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign


@pytest.fixture
def campaign():
    p = PRESETS["paper"]
    return simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=12, seed=9)


def _rows(c, header, quaternion=False, extra=None):
    lines = [",".join(header)]
    for k, (legs, pose) in enumerate(zip(c.session.leg_lengths, c.session.poses, strict=True)):
        if quaternion:
            q = Rotation.from_euler("ZYX", pose[3:][::-1]).as_quat()
            angles = list(q)
        else:
            angles = list(np.rad2deg(pose[3:]))
        values = [*legs, *pose[:3], *angles]
        if extra:
            values = [f"2026-12-13T10:{k:02d}:00", *values]
        lines.append(",".join(v if isinstance(v, str) else f"{float(v):.17g}" for v in values))
    return "\n".join(lines) + "\n"


def test_plain_and_quaternion_csv_agree(campaign):
    g, n = PRESETS["paper"].geometry, campaign.session.noise
    plain = parse_csv_session(
        _rows(campaign, ["l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "roll", "pitch", "yaw"]), g, n
    )
    quat = parse_csv_session(
        _rows(campaign, ["l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "qx", "qy", "qz", "qw"], quaternion=True),
        g,
        n,
    )
    np.testing.assert_allclose(quat.poses, plain.poses, atol=1e-12)
    np.testing.assert_allclose(plain.poses, campaign.session.poses, atol=1e-12)


def test_tracker_export_with_a_column_map(campaign):
    g, n = PRESETS["paper"].geometry, campaign.session.noise
    header = ["Time", *[f"Leg {i}" for i in range(1, 7)], "X [mm]", "Y [mm]", "Z [mm]", "Q1", "Q2", "Q3", "Q0"]
    text = _rows(campaign, header, quaternion=True, extra=True)
    mapping = parse_column_map(
        "l1=Leg 1,l2=Leg 2,l3=Leg 3,l4=Leg 4,l5=Leg 5,l6=Leg 6,x=X [mm],y=Y [mm],z=Z [mm],qx=Q1,qy=Q2,qz=Q3,qw=Q0"
    )
    s = parse_csv_session(text, g, n, mapping)
    np.testing.assert_allclose(s.poses, campaign.session.poses, atol=1e-12)
    with pytest.raises(InputError, match="missing"):
        parse_csv_session(text, g, n)  # without the map the headers are unknown


@pytest.mark.parametrize("bad", ["l1", "leg1=Leg 1", "l1="])
def test_bad_column_maps(bad):
    with pytest.raises(InputError, match="name=column"):
        parse_column_map(bad)


def test_csv_conditions_columns_per_sample_and_mapped(campaign):
    g, n = PRESETS["paper"].geometry, campaign.session.noise
    base = _rows(campaign, ["l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "roll", "pitch", "yaw"]).splitlines()
    rows = [base[0] + ",Elevation_Deg,temperature_c"]
    rows += [f"{line},{30 + k},{5 - 0.5 * k}" for k, line in enumerate(base[1:])]  # a night: both drift
    s = parse_csv_session("\n".join(rows) + "\n", g, n)
    np.testing.assert_allclose(s.conditions[:, 0], 30 + np.arange(12))
    np.testing.assert_allclose(s.conditions[:, 1], 5 - 0.5 * np.arange(12))
    mapped = [rows[0].replace("Elevation_Deg", "EL [deg]").replace("temperature_c", "T leg"), *rows[1:]]
    m = parse_column_map("elevation_deg=EL [deg],temperature_c=T leg")
    np.testing.assert_array_equal(parse_csv_session("\n".join(mapped) + "\n", g, n, m).conditions, s.conditions)
    with pytest.raises(InputError, match=r"samples\[3\]\.conditions\.temperature_c.*Kelvin"):
        bad = [*rows[:4], rows[4].rsplit(",", 1)[0] + ",290", *rows[5:]]
        parse_csv_session("\n".join(bad) + "\n", g, n)
    with pytest.raises(InputError, match=r"missing.*temperature_c"):
        parse_csv_session("\n".join(line.rsplit(",", 1)[0] for line in rows) + "\n", g, n)


@pytest.mark.parametrize(
    ("text", "delimiter"),
    [
        ("l1,l2,l3,x\n657.5,657.5,657.6,0.1\n657.4,657.5,657.6,0.1\n", ","),
        ("L1;L2;L3;X;Y, mm\n657,5;657,5;657,6;0,1;0,2\n657,4;657,5;657,6;0,1;0,2\n", ";"),  # a comma in a header
        ("L1;L2;L3;X\n657.5;657.5;657.6;0.1\n", ";"),
        ("l1\tl2\tl3\tx\n657.5\t657.5\t657.6\t0.1\n", "\t"),
        ("x\n1\n2\n", ","),  # one column: the sniffer cannot tell, comma
    ],
)
def test_the_delimiter_is_sniffed_from_the_first_lines(text, delimiter):
    assert csv_delimiter(text) == delimiter


def test_a_tab_separated_export_reads_as_the_comma_one(campaign):
    g, n = PRESETS["paper"].geometry, campaign.session.noise
    header = ["l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "roll", "pitch", "yaw"]
    comma = parse_csv_session(_rows(campaign, header), g, n)
    tab = parse_csv_session(_rows(campaign, header).replace(",", "\t"), g, n)  # was refused: one unknown column
    assert np.array_equal(comma.poses, tab.poses) and np.array_equal(comma.leg_lengths, tab.leg_lengths)
