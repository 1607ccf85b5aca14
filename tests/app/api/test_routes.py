"""Routes in-process with FastAPI's TestClient: dependencies replaced, no server, no worker pool.

The end-to-end tests (test_service_e2e.py) run the same API through a real
uvicorn process; these check the route logic itself, fast, with
``app.dependency_overrides`` standing in for the token and the dispatcher.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api.deps import get_token, wake_dispatcher
from app.core.config import Settings
from app.main import create_app
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

TOKEN = "route-test-token"


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused-real-token"))
    woken = []
    app.dependency_overrides[get_token] = lambda: TOKEN
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: woken.append(1)
    with TestClient(app, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        c.woken = woken
        yield c


@pytest.fixture(scope="module")
def campaign():
    p = PRESETS["paper"]
    return simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=30, seed=17)


def test_token_dependency_is_what_guards_v1(client):
    assert client.get("/v1/presets").status_code == 200
    r = client.get("/v1/presets", headers={"Authorization": "Bearer unused-real-token"})
    assert r.status_code == 401  # the override replaced the token
    assert r.headers["content-type"].startswith("application/problem+json")


def test_upload_queue_and_wake(client, campaign):
    a = client.post("/v1/actuators", json={"name": "routes", "geometry": "paper"}).json()["id"]
    sid = client.post(f"/v1/actuators/{a}/sessions", json=campaign.session.to_dict()).json()["id"]
    r = client.post(f"/v1/sessions/{sid}/calibrations", json={"method": "least-squares"})
    assert r.status_code == 202 and client.woken == [1]
    job = client.get(r.json()["url"]).json()
    assert job["status"] == "queued" and job["result"] is None
    assert client.get(f"/v1/calibrations/{job['id']}/report").status_code == 409


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"tukey_c": True}, "tukey_c"),
        ({"max_iterations": "5"}, "max_iterations"),
        ({"method": "magic"}, "method"),
        ({"colour": 1}, ""),
    ],
)
def test_options_are_refused_not_coerced(client, campaign, options, field):
    a = client.post("/v1/actuators", json={"name": f"opt-{field}", "geometry": "paper"}).json()["id"]
    sid = client.post(f"/v1/actuators/{a}/sessions", json=campaign.session.to_dict()).json()["id"]
    r = client.post(f"/v1/sessions/{sid}/calibrations", json=options)
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"] and client.woken == []


def test_session_errors_name_the_sample(client):
    a = client.post("/v1/actuators", json={"name": "bad", "geometry": "paper"}).json()["id"]
    body = {
        "noise": {"position_mm": 0.01, "orientation_deg": 0.001},
        "samples": [{"leg_lengths": [650] * 6, "pose": [0, 0, 564, 0, 0, 0]}, {"leg_lengths": [650] * 6, "pose": [1]}],
    }
    r = client.post(f"/v1/actuators/{a}/sessions", json=body)
    assert r.status_code == 422 and r.json()["field"] == "samples[1].pose"
    assert client.get(f"/v1/actuators/{a}/sessions").json() == []


def test_succeeded_calibration_serves_result_schema_ik_and_report(client, campaign, monkeypatch):
    """A stored result (as a worker writes it) is served typed, drives IK and renders a report."""
    _, job_id, result = _succeeded(client, campaign, "done")
    doc = client.get(f"/v1/calibrations/{job_id}").json()
    assert doc["status"] == "succeeded" and len(doc["result"]["parameters"]) == 42
    legs = client.post(
        f"/v1/calibrations/{job_id}/inverse-kinematics", json={"poses": [[0, 0, 564.124, 0, 0, 0]]}
    ).json()["leg_lengths"]
    from kinematics.inverse import leg_lengths

    np.testing.assert_allclose(legs[0], leg_lengths(result.model, PRESETS["paper"].geometry.home_pose), atol=1e-9)
    # report rendering runs in the interactive pool; stand in for it here
    seen = {}

    async def fake_report(result_text, previous, context):
        seen["parameters"] = len(json.loads(result_text)["parameters"])  # the stored text: parsed in the pool
        seen["actuator"] = context["actuator"]
        return "<html>report</html>"

    monkeypatch.setattr(client.app.state.interactive, "report", fake_report)
    r = client.get(f"/v1/calibrations/{job_id}/report")
    assert r.status_code == 200 and r.text == "<html>report</html>" and seen["parameters"] == 42
    assert seen["actuator"] == "done"


def test_openapi_describes_the_result_and_has_clean_operation_ids(client):
    schema = client.get("/openapi.json").json()
    result = schema["components"]["schemas"]["CalibrationPublic"]["properties"]["result"]
    assert "ResultPublic" in str(result)
    assert {"parameters", "covariance", "samples", "identifiability"} <= set(
        schema["components"]["schemas"]["ResultPublic"]["properties"]
    )
    ids = [op["operationId"] for path in schema["paths"].values() for op in path.values()]
    assert "actuators-create_actuator" in ids and not any(i.endswith("_post") or "_v1_" in i for i in ids)
    assert "CalibrationOptions" in schema["components"]["schemas"]
    # every JSON success answer names its schema (no free-form objects for generated clients)
    untyped = [
        (method, path)
        for path, ops in schema["paths"].items()
        for method, op in ops.items()
        for code, answer in op["responses"].items()
        if code.startswith("2") and "$ref" not in str(answer.get("content", {}).get("application/json", {"$ref": 1}))
    ]
    assert untyped == [], untyped


def test_ui_overview_uses_a_fixed_number_of_queries(client, campaign):
    from sqlalchemy import event

    for k in range(4):
        a = client.post("/v1/actuators", json={"name": f"ui{k}", "geometry": "paper"}).json()["id"]
        client.post(f"/v1/actuators/{a}/sessions", json=campaign.session.to_dict())
    engine = client.app.state.engine
    statements = []
    listener = lambda *args: statements.append(args[2])  # noqa: E731
    event.listen(engine, "before_cursor_execute", listener)
    try:
        from app.db import crud

        with client.app.state.sessionmaker() as db:
            rows = crud.actuator_overview(db)
    finally:
        event.remove(engine, "before_cursor_execute", listener)
    assert len(rows) == 4 and all(n == 1 for _, n, _ in rows)
    assert len(statements) == 3  # actuators, session counts, latest calibrations: not one per actuator


def _succeeded(client, campaign, name):
    from app.core.formats import sanitize
    from app.db.models import CalibrationJob

    a = client.post("/v1/actuators", json={"name": name, "geometry": "paper"}).json()["id"]
    sid = client.post(f"/v1/actuators/{a}/sessions", json=campaign.session.to_dict()).json()["id"]
    job_id = client.post(f"/v1/sessions/{sid}/calibrations").json()["id"]
    result = calibrate(campaign.session)
    with client.app.state.sessionmaker() as db:
        job = db.get(CalibrationJob, job_id)
        job.status, job.result = "succeeded", sanitize(result.to_dict())
        db.commit()
    return a, job_id, result


def test_operator_routes_safe_ik_validation_export_and_geometry_consistency(client, campaign):
    import yaml

    a, job_id, result = _succeeded(client, campaign, "operator")
    # a session whose geometry differs from its actuator's is refused, nothing stored
    other = campaign.session.to_dict()
    other["geometry"] = {**other["geometry"], "home_height": 570.0}
    r = client.post(f"/v1/actuators/{a}/sessions", json=other)
    assert r.status_code == 422 and r.json()["field"] == "geometry" and "new actuator" in r.json()["detail"]
    # IK refuses a pose in metres, naming the pose and the limit; experts may override
    ik = f"/v1/calibrations/{job_id}/inverse-kinematics"
    r = client.post(ik, json={"poses": [[0, 0, 564.124, 0, 0, 0], [0, 0, 0.564, 0, 0, 0]]})
    assert r.status_code == 422 and r.json()["field"] == "poses[1]" and "workspace +-50 mm" in r.json()["detail"]
    r = client.post(ik, json={"poses": [[0, 0, 0.564, 0, 0, 0]], "allow_outside_limits": True})
    assert r.status_code == 200 and "not checked" in r.json()["limits"]
    # a held-out session validates the calibration; the figures are stored with it
    held = client.post(f"/v1/actuators/{a}/sessions", json=campaign.validation.to_dict()).json()["id"]
    v = client.post(f"/v1/calibrations/{job_id}/validations", json={"session_id": held}).json()
    assert v["basis"] == "measured" and len(v["measured"]["model"]["per_sample"]["position_mm"]) == 30
    # measured basis: includes the held-out poses' own noise and 5 % impulses; the nominal is 20x worse
    assert 20 * v["position_mm"]["mean"] < v["nominal"]["position_mm"]["mean"]
    history = client.get(f"/v1/actuators/{a}/calibrations").json()
    assert history[0]["validation_position_mm"] == pytest.approx(v["position_mm"]["mean"])
    # the model for control systems
    doc = client.get(f"/v1/calibrations/{job_id}/model").json()
    np.testing.assert_allclose(doc["base_joints"], result.model.base_joints.tolist())
    csv_text = client.get(f"/v1/calibrations/{job_id}/model", params={"format": "csv"}).text
    assert csv_text.splitlines()[0].startswith("leg,px_mm") and len(csv_text.splitlines()) == 7
    legs = yaml.safe_load(client.get(f"/v1/calibrations/{job_id}/model", params={"format": "yaml"}).text)
    leg3 = legs["subcal_model"]["legs"][2]
    assert leg3["length_offset_sigma_mm"] == pytest.approx(result.std[3 * 7 - 4])  # dl3
    assert client.get(f"/v1/calibrations/{job_id}/model", params={"format": "xml"}).status_code == 422


def test_validation_on_the_calibrations_own_session_is_refused_or_stored_as_in_sample(client, campaign):
    a, job_id, _ = _succeeded(client, campaign, "in-sample")
    own = client.get(f"/v1/calibrations/{job_id}").json()["session_id"]
    r = client.post(f"/v1/calibrations/{job_id}/validations", json={"session_id": own})
    assert r.status_code == 422 and r.json()["field"] == "session_id" and "no held-out" in r.json()["detail"]
    assert client.get(f"/v1/calibrations/{job_id}").json()["result"]["validation"] is None  # nothing stored
    # the same samples uploaded again are refused (409); most of them, as another session, are caught by their poses
    doc = campaign.session.to_dict()
    assert client.post(f"/v1/actuators/{a}/sessions", json=doc).status_code == 409
    again = client.post(f"/v1/actuators/{a}/sessions", json={**doc, "samples": doc["samples"][:-1]}).json()["id"]
    r = client.post(f"/v1/calibrations/{job_id}/validations", json={"session_id": again})
    assert r.status_code == 422 and "samples the calibration" in r.json()["detail"]
    r = client.post(f"/v1/calibrations/{job_id}/validations", json={"session_id": own, "in_sample": True})
    assert r.status_code == 200 and r.json()["in_sample"] is True
    stored = client.get(f"/v1/calibrations/{job_id}").json()["result"]["validation"]
    assert stored["in_sample"] is True


def test_designs_respect_the_declared_stroke_and_a_stroke_without_home_is_refused(client):
    from kinematics.geometry import Geometry
    from kinematics.inverse import leg_lengths
    from kinematics.rotations import poses_deg_to_rad

    geometry = PRESETS["paper"].geometry.to_dict()
    refused = client.post("/v1/actuators", json={"name": "no-home", "geometry": {**geometry, "stroke_mm": [500, 600]}})
    assert refused.status_code == 422 and "home pose" in refused.json()["detail"]
    assert refused.json()["field"] == "geometry.stroke_mm"
    narrow = {**geometry, "stroke_mm": [640.0, 680.0]}
    a = client.post("/v1/actuators", json={"name": "narrow", "geometry": narrow}).json()["id"]
    r = client.post(f"/v1/actuators/{a}/designs", json={"samples": 30})
    assert r.status_code == 200, r.text
    legs = leg_lengths(Geometry.from_dict(narrow), poses_deg_to_rad(np.array(r.json()["poses"])))
    assert legs.min() >= 640.0 and legs.max() <= 680.0  # were 567-754 mm
    r = client.post(f"/v1/actuators/{a}/designs", json={"samples": 30, "stroke_mm": [700, 800]})
    assert r.status_code == 422 and "home pose" in r.json()["detail"]
    r = client.post(f"/v1/actuators/{a}/designs", json={"samples": 30, "approach": "both-sides", "scale": 0.3})
    assert r.status_code == 200, r.text
    doc = r.json()
    assert len(doc["poses"]) == 120 and doc["approach"] == "both-sides"
    assert set(doc["leg_term_sigmas"]) == {"backlash", "pitch", "stroke", "scale", "latin_hypercube"}
    assert doc["leg_term_units"]["backlash"] == "mm"
    legs = leg_lengths(Geometry.from_dict(narrow), poses_deg_to_rad(np.array(doc["poses"])))
    assert legs.min() >= 640.0 and legs.max() <= 680.0  # the moves about each pose stay inside the stroke too
    r = client.post(f"/v1/actuators/{a}/designs", json={"samples": 30, "leg_terms": ["stroke"]})
    assert r.status_code == 200 and len(r.json()["poses"]) == 30, r.text
    r = client.post(f"/v1/actuators/{a}/designs", json={"samples": 30, "leg_terms": ["backlash"]})
    assert r.status_code == 422 and r.json()["field"].startswith("leg_terms"), r.text
