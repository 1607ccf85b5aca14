"""The physics terms on the command line: calibrate with gravity-statics and thermal-plates, report, export, design."""

import json

import pytest

from factors.result.document import CalibrationResult
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level
from kinematics.simulate_mismatch import draw_truth, simulate_mismatch_campaign
from tests.app.cli.test_commands import run

SIX = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0), (30.0, 18.0), (60.0, 8.0))


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli-physics")
    p = PRESETS["paper"]
    c = simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), draw_truth(p.geometry, "plates", 2), SIX, seed=2
    )
    names = []
    for k, s in enumerate(c.sessions):
        (d / f"s{k}.json").write_text(json.dumps(s.to_dict()))
        names.append(f"s{k}.json")
    out = run(
        "calibrate",
        *names,
        "--terms",
        "gravity-statics,thermal-plates",
        "--materials",
        "legs=steel,base=aluminium,platform=steel",
        "--report",
        "report.html",
        "-o",
        "R.json",
        cwd=d,
    )
    assert out.returncode == 0, out.stderr
    return d, json.loads((d / "R.json").read_text())


def test_the_terms_and_materials_reach_the_result(calibrated):
    _, doc = calibrated
    assert doc["conditions"]["terms"][:1] == ["gravity"] and "thermal-plates" in doc["conditions"]["requested"]
    assert doc["options"]["materials"] == {"legs": "steel", "base": "aluminium", "platform": "steel"}
    estimates = doc["conditions"]["estimates"]
    if "thermal-plates" in doc["conditions"]["terms"]:
        assert set(estimates["thermal_plates_per_k"]) == {"base", "platform"}
    r = CalibrationResult.from_dict(doc)
    assert r.layout.plates == ("thermal-plates" in doc["conditions"]["terms"])


def test_the_report_shows_the_expansion_table_and_flags_an_implausible_material(calibrated):
    d, doc = calibrated
    html = (d / "report.html").read_text()
    assert "expansion" in html and "legs (mean alpha)" in html
    if "thermal-plates" in doc["conditions"]["terms"]:
        # the truth's platform ring is aluminium (23 ppm/K) but steel was declared: outside 10-17.5 ppm/K,
        # unless the steel prior held the estimate inside (then the prior remark says so)
        assert "outside steel" in html or "set mostly by the prior" in html


def test_the_yaml_export_carries_the_physics_terms(calibrated):
    d, doc = calibrated
    out = run("export", "R.json", "--format", "yaml", "-o", "model.yaml", cwd=d)
    assert out.returncode == 0, out.stderr
    text = (d / "model.yaml").read_text()
    terms = doc["conditions"]["terms"]
    assert ("statics_w_mm" in text) == ("gravity-statics" in terms)
    assert ("thermal_plates" in text) == ("thermal-plates" in terms)


def test_bad_materials_name_the_option(calibrated):
    d, _ = calibrated
    out = run("calibrate", "s0.json", "--materials", "legs", cwd=d)
    assert out.returncode != 0 and "--materials" in out.stderr and "part=material" in out.stderr
    out = run("calibrate", "s0.json", "--materials", "legs=wood", cwd=d)
    assert out.returncode != 0 and "materials.legs" in out.stderr and "Traceback" not in out.stderr


def test_design_for_the_statics_term_says_how_well_it_is_determined(tmp_path):
    out = run(
        "design", "--samples", "20", "--candidates", "300", "--conditions", "--terms", "gravity-statics",
        "-o", "d.json", cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "d.json").read_text())
    sigmas = doc["term_sigmas"]
    assert sigmas["gravity-statics"] < sigmas["latin_hypercube"]["gravity-statics"]
    assert doc["conditions"]["terms"] == ["gravity", "gravity-statics"] and len(doc["poses"]) == 20
    assert "gravity-statics 1-sigma" in out.stderr
