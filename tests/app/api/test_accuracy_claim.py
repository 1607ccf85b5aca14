"""The accuracy claim over the service: stored with the result and its summary, held to the actuator's required
accuracy, shown in the report and the actuator page; designs recommend conditions; the CLI prints the claim."""

from __future__ import annotations

import json
import subprocess
import sys

import httpx
import pytest

from app.client import Subcal, SubcalError
from benchmarks.local_server import TOKEN, Server
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level
from kinematics.simulate_mismatch import draw_truth, simulate_mismatch_campaign

SIX = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0), (30.0, 18.0), (60.0, 8.0))


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("adequacy"), SUBCAL_WORKERS="1") as server:
        yield server


@pytest.fixture(scope="module")
def statics():
    p = PRESETS["paper"]
    truth = draw_truth(p.geometry, "statics", 0)
    return simulate_mismatch_campaign(p.geometry, p.workspace, noise_for_level("mid"), truth, SIX, seed=0)


def test_an_inadequate_model_is_held_to_the_actuators_required_accuracy(srv, statics):
    with Subcal(srv.url, TOKEN) as api:
        strict = api.create_actuator("strict", "paper", required_accuracy_mm=0.01)["id"]
        loose = api.create_actuator("loose", "paper", required_accuracy_mm=0.1)["id"]
        for actuator in (strict, loose):
            ids = [api.upload_session(actuator, s.to_dict())["id"] for s in statics.sessions]
            job = api.calibrate_sessions(actuator, ids, {"terms": ["gravity", "thermal"]})
            a = job["result"]["accuracy"]
            assert a["model_adequate"] is False and a["predicted_position_mm"] > 0.01
            assert a["cross_validation"]["basis"] == "leave-one-session-out"
            usable = job["result"]["quality"]["usable"]
            assert usable is (actuator == loose), job["result"]["quality"]["reasons"]
            history = api.history(actuator)[0]
            assert history["model_adequate"] is False
            assert history["predicted_position_mm"] == pytest.approx(a["predicted_position_mm"])
            report = api.report(job["id"])
            assert "Does the model describe the data?" in report and "What self-calibration cannot see" in report
        api.calibrate(ids[0])  # a second calibration of the loose actuator: the trend panels appear
    with httpx.Client(base_url=srv.url) as c:
        cookie = c.post("/login", data={"token": TOKEN}).cookies["subcal_session"]
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": cookie}) as c:
        page = c.get(f"/ui/actuators/{loose}").text
    assert "predicted 0.0" in page and "model misses an effect" in page
    assert "predicted command error (mm); red: the model misses an effect" in page


def test_a_declared_requirement_is_a_verdict_of_its_own_everywhere(srv):
    from kinematics.simulate import simulate_campaign

    p = PRESETS["paper"]
    session = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=50, seed=1).session
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("required", "paper", required_accuracy_mm=0.005)["id"]
        job = api.calibrate(api.upload_session(actuator, session.to_dict())["id"])
        result = job["result"]
        predicted = result["accuracy"]["predicted_position_mm"]
        assert predicted > 0.005 and result["quality"]["usable"] is True  # usable, yet short of the requirement
        requirement = result["accuracy"]["requirement"]
        assert requirement["meets"] is False and requirement["required_position_mm"] == 0.005
        said = f"does not meet the required 0.005 mm (predicted {predicted:.2g})"
        assert requirement["statement"] == said and any(said in w for w in result["warnings"])
        history = api.history(actuator)[0]
        assert history["meets_requirement"] is False and history["required_position_mm"] == 0.005
        report = api.report(job["id"])
        assert "Does NOT meet the requirement." in report and said in report
    with httpx.Client(base_url=srv.url) as c:
        cookie = c.post("/login", data={"token": TOKEN}).cookies["subcal_session"]
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": cookie}) as c:
        page = c.get(f"/ui/actuators/{actuator}").text
    assert "DOES NOT MEET the required 0.005 mm" in page  # was a green "Usable" and nothing else


def test_a_design_recommends_conditions_and_names_a_bad_range(srv):
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("design", "paper")["id"]
        doc = api.design(actuator, samples=20, conditions={"terms": ["gravity", "thermal"]})
        assert len(doc["conditions"]["calibration"]) == 6 and doc["conditions"]["per_leg_functions"] == 4
        with pytest.raises(SubcalError) as err:
            api.design(actuator, samples=20, conditions={"elevation_range_deg": [80, 20]})
        assert err.value.status == 422 and "elevation_range_deg" in str(err.value)


def test_a_declared_tracker_scale_is_stored_and_widens_the_claim(srv, statics):
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("scale", "paper")["id"]
        session = {**statics.sessions[1].to_dict(), "tracker_scale_ppm": 50.0}
        sid = api.upload_session(actuator, session)["id"]
        assert api.session(sid)["document"]["tracker_scale_ppm"] == 50.0
        a = api.calibrate(sid)["result"]["accuracy"]
        assert a["unseen"]["tracker_scale_ppm"] == 50.0 and a["unseen"]["position_mm"] > 0.02
        assert a["predicted_position_mm"] > a["unseen"]["position_mm"]
        with pytest.raises(SubcalError) as err:
            api.upload_session(actuator, {**session, "tracker_scale_ppm": "5"})
        assert err.value.status == 422 and "tracker_scale_ppm" in str(err.value)


def test_the_cli_prints_the_claim(tmp_path, statics):
    paths = []
    for k, s in enumerate(statics.sessions):
        path = tmp_path / f"s{k}.json"
        path.write_text(json.dumps(s.to_dict()))
        paths.append(str(path))
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "calibrate",
            *paths,
            "--terms",
            "gravity,thermal",
            "-o",
            str(tmp_path / "r.json"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert "predicted command accuracy: 0.0" in p.stderr and "MISSES an effect" in p.stderr
