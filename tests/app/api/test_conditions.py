"""Campaigns across elevation and temperature over HTTP and the Python client (live server, SQLite)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.local_server import TOKEN, Server
from kinematics.geometry import PRESETS
from kinematics.metrics import commanded_pose_errors_at
from kinematics.rotations import poses_rad_to_deg
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign

PROTOCOL = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("srv-conditions")) as srv:
        yield srv


@pytest.fixture(scope="module")
def campaign():
    p = PRESETS["paper"]
    return simulate_conditions_campaign(p.geometry, p.workspace, noise_for_level("mid"), PROTOCOL, seed=8)


def test_multi_session_calibration_with_terms_commands_at_conditions(server, campaign):
    from app.client import Subcal, SubcalError

    with Subcal(server.url, TOKEN) as api:
        actuator = api.create_actuator("conditions campaign", "paper")["id"]
        ids = [api.upload_session(actuator, s.to_dict())["id"] for s in campaign.sessions]
        job = api.calibrate_sessions(actuator, ids, {"terms": ["gravity", "thermal"]}, timeout=120)
        assert job["status"] == "succeeded", job.get("error")
        assert job["session_ids"] == ids
        result = job["result"]
        assert result["conditions"]["terms"] == ["gravity", "thermal"]
        assert all(t["supported"] for t in result["conditions"]["tests"])
        assert [s["n_samples"] for s in result["sessions"]] == [30] * 4
        # command the held-out poses at their conditions and measure them on the true machine
        session, poses = campaign.held_out[0], campaign.held_out_poses[0]
        at = {"elevation_deg": 30.0, "temperature_c": 12.0}
        answer = api.inverse_kinematics(job["id"], poses_rad_to_deg(poses).tolist(), conditions=at)
        assert answer["conditions"]["note"] == "commanded at the given conditions"
        legs = np.array(answer["leg_lengths"])
        reached = campaign.true_terms.static_from_commands(campaign.truth, legs, session.conditions)
        from kinematics.forward import forward_kinematics

        fk = forward_kinematics(campaign.truth, reached, initial=poses)
        error = np.linalg.norm(fk.poses[:, :3] - poses[:, :3], axis=1)
        static_error, _ = commanded_pose_errors_at(
            campaign.truth.__class__.from_dict(result["model"]),
            None,
            campaign.truth,
            campaign.true_terms,
            poses,
            session.conditions,
        )
        assert error.mean() < 0.02 and error.mean() < static_error.mean() / 3
        back = api.forward_kinematics(job["id"], legs.tolist(), conditions=at)
        np.testing.assert_allclose(np.array(back["poses"]), poses_rad_to_deg(poses), atol=1e-6)
        assert back["conditions"]["note"] == "commanded at the given conditions"
        # without conditions: at the reference, said so
        r = api._json(
            "POST", f"/v1/calibrations/{job['id']}/inverse-kinematics", json={"poses": [[0, 0, 564.124, 0, 0, 0]]}
        )
        assert "reference conditions" in r["conditions"]["note"]
        assert "subcal_compensation" in api.model(job["id"], "compensation")  # the parsed table
        table = api.model(job["id"], "compensation", reference_pose=[10, 0, 566, 0, 0, 1])
        assert table["subcal_compensation"]["reference_pose"]["pose"] == [10, 0, 566, 0, 0, 1]
        try:
            api.model(job["id"], "compensation", reference_pose=[0, 0, 0.566, 0, 0, 0])
        except SubcalError as exc:
            assert exc.status == 422 and exc.field == "reference_pose[0]", exc.field
        else:
            raise AssertionError("a reference pose in metres was accepted")
        assert "Conditions" in api.report(job["id"])
        for body, field in (
            ({"sessions": [ids[0], 10_000]}, "sessions[1]"),
            ({"sessions": [ids[0], ids[0]]}, "sessions"),
            ({"sessions": ids, "options": {"terms": ["wind"]}}, "options.terms"),
        ):
            try:
                api._json("POST", f"/v1/actuators/{actuator}/calibrations", json=body)
            except SubcalError as exc:
                assert exc.status == 422 and exc.field.startswith(field), (exc.field, exc.detail)
            else:
                raise AssertionError(f"accepted {body}")
        # two elevations cannot identify gravity: refused at once, saying why, and nothing is queued
        before = len(api.history(actuator))
        try:
            api.calibrate_sessions(actuator, ids[:2], {"terms": ["gravity"]}, timeout=120)
        except SubcalError as exc:
            assert (
                exc.status == 422 and exc.field == "options.terms" and "three or more distinct elevations" in exc.detail
            )
        else:
            raise AssertionError("gravity from two elevations was accepted")
        assert len(api.history(actuator)) == before
        try:
            api.inverse_kinematics(
                job["id"], [[0, 0, 564.124, 0, 0, 0]], conditions={"elevation_deg": 30, "temperature_c": 290}
            )
        except SubcalError as exc:
            assert exc.status == 422 and "temperature_c" in exc.field
        else:
            raise AssertionError("a temperature in Kelvin was accepted")


def test_multi_session_requests_are_checked_before_queueing(tmp_path, campaign):
    """In-process: the sample limit over all sessions, mixed frames, and what is queued (nothing)."""
    from dataclasses import replace

    from fastapi.testclient import TestClient

    from app.api.deps import get_token, wake_dispatcher
    from app.core.config import Settings
    from app.main import create_app

    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused", max_samples=70))
    app.dependency_overrides[get_token] = lambda: "t"
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    with TestClient(app, headers={"Authorization": "Bearer t"}) as client:
        a = client.post("/v1/actuators", json={"name": "limits", "geometry": "paper"}).json()["id"]
        ids = [client.post(f"/v1/actuators/{a}/sessions", json=s.to_dict()).json()["id"] for s in campaign.sessions]
        tracker = replace(campaign.sessions[3], frame="tracker").to_dict()
        ids.append(client.post(f"/v1/actuators/{a}/sessions", json=tracker).json()["id"])
        url = f"/v1/actuators/{a}/calibrations"
        r = client.post(url, json={"sessions": ids[:3]})
        assert r.status_code == 422 and r.json()["field"] == "sessions" and "limit of 70" in r.json()["detail"]
        r = client.post(url, json={"sessions": [ids[0], ids[4]]})
        assert r.status_code == 422 and r.json()["field"] == "sessions[1].frame", r.json()
        assert client.get(f"/v1/actuators/{a}/calibrations").json() == []
        r = client.post(url, json={"sessions": ids[:2]})
        assert r.status_code == 202
        assert client.get(r.json()["url"]).json()["session_ids"] == ids[:2]
        # what the actuator says about its legs is the default of its calibrations; the request overrides it
        defaults = {
            "thermal_expansion_per_k": 2.3e-5,
            "reference_conditions": {"elevation_deg": 45, "temperature_c": 10},
        }
        b = client.post(
            "/v1/actuators", json={"name": "aluminium", "geometry": "paper", "condition_defaults": defaults}
        )
        assert b.status_code == 201 and b.json()["condition_defaults"]["thermal_expansion_per_k"] == 2.3e-5
        sid = client.post(f"/v1/actuators/{b.json()['id']}/sessions", json=campaign.sessions[0].to_dict()).json()["id"]
        from app.db.models import CalibrationJob

        for body, expected in (({}, 2.3e-5), ({"thermal_expansion_per_k": 1.7e-5}, 1.7e-5)):
            job = client.post(f"/v1/sessions/{sid}/calibrations", json=body).json()["id"]
            with client.app.state.sessionmaker() as db:
                options = db.get(CalibrationJob, job).options
            assert options["thermal_expansion_per_k"] == expected
            assert options["reference_conditions"] == {"elevation_deg": 45.0, "temperature_c": 10.0}
        bad = client.post(
            "/v1/actuators",
            json={"name": "k", "geometry": "paper", "condition_defaults": {"thermal_expansion_per_k": 0.1}},
        )
        assert bad.status_code == 422


def test_a_payload_and_materials_declared_on_the_actuator_reach_the_physics_terms(server):
    """The geometry's payload ties the statics to one compliance per leg; the actuator's materials set the priors."""
    from app.client import Subcal
    from kinematics.simulate_mismatch import draw_truth, simulate_mismatch_campaign

    p = PRESETS["paper"]
    six = (*PROTOCOL, (30.0, 18.0), (60.0, 8.0))
    c = simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), draw_truth(p.geometry, "statics", 1), six
    )
    geometry = {**p.geometry.to_dict(), "payload": {"mass_kg": 1 / 9.80665, "center_of_mass_mm": [0, 0, 300]}}
    defaults = {"materials": {"legs": "steel", "base": "steel", "platform": "steel"}}
    with Subcal(server.url, TOKEN) as api:
        actuator = api.create_actuator("statics rig", geometry, condition_defaults=defaults)["id"]
        ids = []
        for s in c.sessions:
            doc = s.to_dict()
            doc["geometry"] = geometry
            ids.append(api.upload_session(actuator, doc)["id"])
        job = api.calibrate_sessions(actuator, ids, {"terms": ["gravity-statics", "thermal-plates"]}, timeout=180)
        assert job["status"] == "succeeded", job.get("error")
        result = job["result"]
        assert result["options"]["materials"] == defaults["materials"]
        tests = {t["term"]: t for t in result["conditions"]["tests"]}
        assert tests["gravity-statics"]["n_parameters"] == 6 and tests["gravity-statics"]["supported"]
        assert tests["thermal-plates"]["n_parameters"] == 2
        assert "gravity_statics_mm" in result["conditions"]["estimates"]
