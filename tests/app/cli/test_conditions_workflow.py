"""The conditions workflow on the command line: simulate, calibrate together, command at conditions, export."""

import json

import numpy as np
import pytest

from tests.app.cli.test_commands import run


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli-conditions")
    p = run(
        "simulate",
        "--conditions",
        "20:15,45:5,70:20,88:10",
        "--samples",
        "30",
        "--seed",
        "2",
        "-o",
        "day.json",
        "--validation",
        "held.json",
        "--truth",
        "truth.json",
        cwd=d,
    )
    assert p.returncode == 0, p.stderr
    assert "day-1.json, day-2.json, day-3.json, day-4.json, held-1.json, held-2.json" in p.stderr
    days = [f"day-{k}.json" for k in range(1, 5)]
    p = run(
        "calibrate",
        *days,
        "--terms",
        "gravity,thermal",
        "-o",
        "R.json",
        "--validation",
        "held-1.json",
        "--truth",
        "truth.json",
        "--report",
        "R.html",
        cwd=d,
    )
    assert p.returncode == 0, p.stderr
    assert "condition terms: gravity, thermal" in p.stderr and "of 4 sessions" in p.stderr
    return d


def test_simulated_sessions_carry_their_conditions(campaign):
    doc = json.loads((campaign / "day-3.json").read_text())
    assert doc["conditions"] == {"elevation_deg": 70.0, "temperature_c": 20.0}
    truth = json.loads((campaign / "truth.json").read_text())
    assert set(truth["condition_terms"]) == {"reference", "gravity_mm", "thermal_per_k"}


def test_calibration_result_validation_and_report(campaign):
    r = json.loads((campaign / "R.json").read_text())
    assert r["conditions"]["terms"] == ["gravity", "thermal"] and len(r["parameters"]) == 60
    # held-out session at (30 deg, 12 C) on the true machine: a few hundredths of a mm at most
    assert r["validation"]["basis"] == "truth" and r["validation"]["position_mm"]["mean"] < 0.02
    html = (campaign / "R.html").read_text()
    assert "Conditions: elevation and temperature" in html and "extrapolated" in html
    assert "30 samples at 20.0 deg, 15.0 C" in html  # the sessions calibrated together, in the facts


def test_ik_at_conditions_differs_from_reference_and_round_trips_through_fk(campaign):
    (campaign / "P.json").write_text(json.dumps({"poses": [[0, 0, 564.124, 0, 0, 0], [5, -3, 560, 0.1, 0, 0.2]]}))
    at_ref = run("ik", "--model", "R.json", "--poses", "P.json", cwd=campaign)
    assert at_ref.returncode == 0 and "reference conditions" in at_ref.stderr
    cold = run(
        "ik", "--model", "R.json", "--poses", "P.json", "--elevation-deg", "30", "--temperature-c", "0", cwd=campaign
    )
    assert cold.returncode == 0 and "outside the calibrated range" in cold.stderr
    legs_ref = np.array(json.loads(at_ref.stdout)["leg_lengths"])
    legs_cold = np.array(json.loads(cold.stdout)["leg_lengths"])
    assert 0.05 < np.abs(legs_cold - legs_ref).max() < 1.0  # 12.5 K of steel on ~650 mm legs, and gravity
    (campaign / "L.json").write_text(json.dumps({"leg_lengths": legs_cold.tolist()}))
    fk = run(
        "fk",
        "--model",
        "R.json",
        "--leg-lengths",
        "L.json",
        "--elevation-deg",
        "30",
        "--temperature-c",
        "0",
        cwd=campaign,
    )
    assert fk.returncode == 0, fk.stderr
    np.testing.assert_allclose(
        json.loads(fk.stdout)["poses"], [[0, 0, 564.124, 0, 0, 0], [5, -3, 560, 0.1, 0, 0.2]], atol=1e-6
    )
    half = run("ik", "--model", "R.json", "--poses", "P.json", "--temperature-c", "0", cwd=campaign)
    assert half.returncode == 2 and "--elevation-deg" in half.stderr


def test_compensation_export_states_its_residual(campaign):
    p = run("export", "R.json", "--format", "compensation", cwd=campaign)
    assert p.returncode == 0, p.stderr
    table = json.loads(p.stdout)["subcal_compensation"]
    assert table["basis"] == ["1", "e", "e^2", "e^3", "t"] and len(table["coefficients"]["z_mm"]) == 5
    assert max(table["fit_max_at_reference_pose"].values()) < 1e-3
    assert 0 < table["workspace_residual"]["max"]["x_mm"] < 0.1
    off_home = run("export", "R.json", "--format", "compensation", "--reference-pose", "20,0,570,0,1,0", cwd=campaign)
    assert (
        off_home.returncode == 0
        and json.loads(off_home.stdout)["subcal_compensation"]["reference_pose"]["pose"][0] == 20
    )
    outside = run("export", "R.json", "--format", "compensation", "--reference-pose", "200,0,570,0,1,0", cwd=campaign)
    assert outside.returncode == 2 and "reference_pose[0]" in outside.stderr and "workspace" in outside.stderr
    json_export = run("export", "R.json", "--format", "json", cwd=campaign)
    assert "reference conditions" in json_export.stderr  # the Geometry alone lacks the terms: said so


def test_unidentifiable_terms_name_the_files(campaign):
    p = run("calibrate", "day-1.json", "day-2.json", "--terms", "gravity", cwd=campaign)
    assert p.returncode == 2 and "three or more distinct elevations" in p.stderr
    p = run("calibrate", "day-1.json", "day-2.json", "--terms", "wind", cwd=campaign)
    assert p.returncode == 2 and "options.terms" in p.stderr


def test_validating_on_a_session_without_conditions_says_where(campaign):
    doc = json.loads((campaign / "held-2.json").read_text())
    del doc["conditions"]
    (campaign / "held-bare.json").write_text(json.dumps(doc))
    p = run("validate", "R.json", "held-bare.json", cwd=campaign)
    assert p.returncode == 0 and "validated at the reference (55.75 deg, 12.5 C)" in p.stderr, p.stderr
