"""End to end through a real uvicorn server (SQLite, and PostgreSQL when SUBCAL_TEST_DATABASE_URL is set)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from benchmarks.local_server import Server, wait_for_job
from kinematics.geometry import PRESETS, Geometry
from kinematics.metrics import commanded_pose_errors
from kinematics.simulate import noise_for_level, simulate_campaign

DATABASES = ["sqlite"] + (["postgresql"] if os.environ.get("SUBCAL_TEST_DATABASE_URL") else [])


@pytest.fixture(scope="module", params=DATABASES)
def server(request, tmp_path_factory):
    url = os.environ["SUBCAL_TEST_DATABASE_URL"] if request.param == "postgresql" else None
    if url:
        _reset_postgres(url)
    with Server(tmp_path_factory.mktemp(f"srv-{request.param}"), database_url=url) as srv:
        yield srv


def _reset_postgres(url: str) -> None:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.begin() as c:
        c.execute(text("DROP SCHEMA public CASCADE; CREATE SCHEMA public"))
    engine.dispose()


@pytest.fixture(scope="module")
def campaign(paper):
    return simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid", 3), n_samples=50, seed=21)


@pytest.fixture(scope="module")
def paper():
    return PRESETS["paper"]


def _actuator(client, name):
    r = client.post("/v1/actuators", json={"name": name, "geometry": "paper"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_health_is_open_and_v1_needs_the_token(server):
    with server.client(token=None) as anon:
        assert anon.get("/health").json()["status"] == "ok"
        r = anon.get("/v1/actuators")
        assert r.status_code == 401
        assert r.headers["content-type"].startswith("application/problem+json")
        assert r.json()["status"] == 401
    with server.client(token="wrong") as bad:
        assert bad.get("/v1/presets").status_code == 401


def test_calibration_end_to_end_json(server, campaign):
    with server.client() as c:
        actuator = _actuator(c, "e2e-json")
        r = c.post(f"/v1/actuators/{actuator}/sessions", json=campaign.session.to_dict())
        assert r.status_code == 201, r.text
        session_id = r.json()["id"]
        assert c.get(f"/v1/sessions/{session_id}").json()["n_samples"] == 50
        r = c.post(f"/v1/sessions/{session_id}/calibrations", json={"method": "robust"})
        assert r.status_code == 202
        assert r.headers["location"] == r.json()["url"]
        job = wait_for_job(c, r.json()["url"])
        assert job["status"] == "succeeded", job["error"]
        result = job["result"]
        cov = np.array(result["covariance"])
        assert cov.shape == (42, 42)
        np.testing.assert_allclose(cov, cov.T, atol=1e-15)
        assert np.linalg.eigvalsh(cov).min() > 0
        model = Geometry.from_dict(result["model"])
        before, _ = commanded_pose_errors(Geometry.from_dict("paper"), campaign.truth, campaign.validation_poses)
        after, _ = commanded_pose_errors(model, campaign.truth, campaign.validation_poses)
        assert after.mean() < 0.05 * before.mean()
        # kinematics with the calibrated model
        poses = [[0, 0, 564.124, 0, 0, 0], [10, 5, 570, 1, -1, 2]]
        legs = c.post(f"/v1/calibrations/{job['id']}/inverse-kinematics", json={"poses": poses}).json()["leg_lengths"]
        back = c.post(f"/v1/calibrations/{job['id']}/forward-kinematics", json={"leg_lengths": legs}).json()
        assert back["converged"] == [True, True]
        np.testing.assert_allclose(back["poses"], poses, atol=1e-8)
        report = c.get(f"/v1/calibrations/{job['id']}/report")
        assert report.status_code == 200 and report.headers["content-type"].startswith("text/html")
        assert "data:image/png;base64," in report.text
        history = c.get(f"/v1/actuators/{actuator}/calibrations").json()
        assert [h["id"] for h in history] == [job["id"]] and history[0]["converged"] is True


def test_csv_upload(server, campaign):
    rows = ["l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw"]
    doc = campaign.session.to_dict()
    rows += [",".join(map(repr, s["leg_lengths"] + s["pose"])) for s in doc["samples"]]
    text = "\n".join(rows) + "\n"
    with server.client() as c:
        actuator = _actuator(c, "e2e-csv")
        r = c.post(
            f"/v1/actuators/{actuator}/sessions",
            params={"position_mm": 0.05 / 3, "orientation_deg": 0.005 / 3},
            content=text,
            headers={"content-type": "text/csv"},
        )
        assert r.status_code == 201, r.text
        stored = c.get(f"/v1/sessions/{r.json()['id']}").json()
        assert stored["n_samples"] == 50 and stored["content_type"] == "text/csv"
        job = wait_for_job(c, c.post(f"/v1/sessions/{r.json()['id']}/calibrations").json()["url"])
        assert job["status"] == "succeeded"


@pytest.mark.parametrize(
    ("body", "status", "field"),
    [
        (
            {
                "noise": {"position_mm": 0.01, "orientation_deg": 0.001},
                "samples": [{"leg_lengths": [1, 2], "pose": [0] * 6}],
            },
            422,
            "samples[0].leg_lengths",
        ),
        (
            {
                "noise": {"position_mm": 0.01, "orientation_deg": 0.001},
                "samples": [{"leg_lengths": [650] * 6, "pose": [0] * 6, "colour": 1}],
            },
            422,
            "samples[0]",
        ),
        (
            {
                "noise": {"position_mm": -1, "orientation_deg": 0.001},
                "samples": [{"leg_lengths": [650] * 6, "pose": [0] * 6}],
            },
            422,
            "noise.position_mm",
        ),
    ],
)
def test_bad_sessions_are_4xx_problems_and_store_nothing(server, body, status, field):
    with server.client() as c:
        actuator = _actuator(c, f"bad-{field}-{status}")
        r = c.post(f"/v1/actuators/{actuator}/sessions", json=body)
        assert r.status_code == status
        problem = r.json()
        assert problem["field"] == field and field in problem["detail"]
        assert c.get(f"/v1/actuators/{actuator}/sessions").json() == []


def test_malformed_bodies(server):
    with server.client() as c:
        actuator = _actuator(c, "malformed")
        for content, ctype, status in [
            (b"{not json", "application/json", 422),
            (b"", "application/json", 422),
            (b'{"noise": {"position_mm": NaN, "orientation_deg": 0.001}, "samples": []}', "application/json", 422),
            (b"l1,l2\n1,2\n", "text/csv", 422),
            (b"<xml/>", "application/xml", 415),
        ]:
            r = c.post(f"/v1/actuators/{actuator}/sessions", content=content, headers={"content-type": ctype})
            assert r.status_code == status, (content, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
        assert c.get(f"/v1/actuators/{actuator}/sessions").json() == []
        assert c.post("/v1/actuators", json={"name": "x", "geometry": "paper", "extra": 1}).status_code == 422
        assert c.get("/v1/actuators/999999").status_code == 404
        assert c.post("/v1/calibrations/999999/inverse-kinematics", json={"poses": [[0] * 6]}).status_code == 404


def test_metrics_and_docs(server):
    with server.client(token=None) as anon:
        text = anon.get("/metrics").text
        assert "subcal_http_requests_total" in text and "subcal_queue_length" in text
        schema = anon.get("/openapi.json").json()
        assert "/v1/actuators/{actuator_id}/sessions" in schema["paths"]
        assert "SessionCreate" in schema["components"]["schemas"]
        assert anon.get("/docs").status_code == 200


def test_data_survives_a_restart(server, campaign):
    with server.client() as c:
        actuator = _actuator(c, "persist")
        sid = c.post(f"/v1/actuators/{actuator}/sessions", json=campaign.session.to_dict()).json()["id"]
        job = wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
    server.stop()
    server.start()
    with server.client() as c:
        assert c.get(f"/v1/actuators/{actuator}").json()["name"] == "persist"
        stored = c.get(f"/v1/sessions/{sid}").json()
        assert stored["document"]["samples"][3]["pose"] == pytest.approx(
            campaign.session.to_dict()["samples"][3]["pose"]
        )
        again = c.get(f"/v1/calibrations/{job['id']}").json()
        assert again["status"] == "succeeded" and json.dumps(again["result"]) == json.dumps(job["result"])


def test_designs_and_drift(server, paper):
    from dataclasses import replace

    from kinematics.inverse import leg_lengths

    with server.client() as c:
        actuator = _actuator(c, "drift")
        assert c.get(f"/v1/actuators/{actuator}/drift").status_code == 409
        r = c.post(f"/v1/actuators/{actuator}/designs", json={"samples": 40, "scale": 0.5, "candidates": 600})
        assert r.status_code == 200, r.text
        design = r.json()
        assert len(design["poses"]) == 40 and design["criterion"] == "d-optimal"
        assert max(abs(p[0]) for p in design["poses"]) <= 25.0  # half of +-50 mm
        # two campaigns of the same machine on the designed poses, then a third after dp2x moved 1 mm
        from kinematics.rotations import poses_deg_to_rad

        poses = poses_deg_to_rad(np.array(design["poses"]))
        theta = np.random.default_rng(5).uniform(-1, 1, 42)
        jobs = []
        for k, shift in enumerate([0.0, 0.0, 1.0]):
            t = theta.copy()
            t[7] += shift
            camp = simulate_campaign(
                paper.geometry,
                paper.workspace,
                noise_for_level("mid"),
                seed=600 + k,
                calibration_poses=poses,
                impulse_probability=0.0,
            )
            session = replace(camp.session, leg_lengths=leg_lengths(paper.geometry.with_parameters(t), poses))
            sid = c.post(f"/v1/actuators/{actuator}/sessions", json=session.to_dict()).json()["id"]
            jobs.append(wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])["id"])
        same = c.get(f"/v1/actuators/{actuator}/drift", params={"from_id": jobs[0], "to_id": jobs[1]}).json()
        assert same["dof"] == 42 and same["changed"] is False and same["significant"] == []
        moved = c.get(f"/v1/actuators/{actuator}/drift").json()  # default: the last two
        assert (moved["from_calibration"], moved["to_calibration"]) == (jobs[1], jobs[2])
        assert moved["changed"] is True and "dp2x" in moved["significant"]
        report = c.get(f"/v1/calibrations/{jobs[2]}/report").text
        assert "Drift since the previous calibration" in report and "dp2x" in report
        assert c.get(f"/v1/actuators/{actuator}/drift", params={"from_id": 999999, "to_id": jobs[0]}).status_code == 404


def test_quality_gate_and_tracker_reregistration_over_http(server, paper):
    from dataclasses import replace

    from kinematics.inverse import leg_lengths
    from kinematics.session import Noise
    from kinematics.simulate import add_measurement_noise
    from kinematics.transforms import invert, matrix_pose, pose_matrix
    from tests.factors.result.test_registration import _tracker_campaign

    with server.client() as c:
        actuator = _actuator(c, "gate")
        camp = simulate_campaign(
            paper.geometry, paper.workspace, Noise(0.0167, 0.00167), n_samples=30, scale=0.1, seed=3
        )
        doc = camp.session.to_dict()
        for sample in doc["samples"]:
            sample["pose"][3:] = np.deg2rad(sample["pose"][3:]).tolist()  # radians where degrees belong
        refused = c.post(f"/v1/actuators/{actuator}/sessions", json=doc)
        assert refused.status_code == 422 and "radians" in refused.text  # refused at upload, nothing stored
        from tests.conftest import corrupted_session

        sid = c.post(f"/v1/actuators/{actuator}/sessions", json=corrupted_session().to_dict()).json()["id"]
        job = wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
        assert job["status"] == "failed" and "rejected as outliers" in job["error"]["detail"]
        assert job["result"]["quality"]["usable"] is False  # kept, for the report
        report = c.get(f"/v1/calibrations/{job['id']}/report")
        assert report.status_code == 200 and "NOT USABLE" in report.text
        ik = c.post(f"/v1/calibrations/{job['id']}/inverse-kinematics", json={"poses": [[0, 0, 564.124, 0, 0, 0]]})
        assert ik.status_code == 409

        tracker, _, truth, _, X, Y, targets = _tracker_campaign(6)
        actuator = _actuator(c, "tracker")
        sid = c.post(f"/v1/actuators/{actuator}/sessions", json=tracker.to_dict()).json()["id"]
        job = wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
        assert job["status"] == "succeeded", job["error"]
        X2 = pose_matrix(np.r_[150.0, 60.0, -30.0, 0.01, 0.02, -0.01]) @ X
        noisy, _ = add_measurement_noise(
            matrix_pose(invert(X2) @ pose_matrix(targets) @ Y), tracker.noise, np.random.default_rng(3), 0.0
        )
        day2 = replace(tracker, leg_lengths=leg_lengths(truth, targets), poses=noisy)
        sid2 = c.post(f"/v1/actuators/{actuator}/sessions", json=day2.to_dict()).json()["id"]
        r = c.post(f"/v1/calibrations/{job['id']}/registrations", json={"session_id": sid2})
        assert r.status_code == 200, r.text
        doc = r.json()
        assert doc["leg_rms_before_mm"] > 10 > 0.1 > doc["leg_rms_after_mm"]
        assert doc["validation"]["position_mm"]["mean"] < 0.05
        assert c.post(f"/v1/calibrations/{job['id']}/registrations", json={"session_id": 999999}).status_code == 404


def test_python_client_runs_a_campaign_against_the_live_server(server, paper):
    from app.client import Subcal, SubcalError
    from benchmarks.local_server import TOKEN

    camp = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid", 3), n_samples=40, seed=44)
    with Subcal(server.url, TOKEN) as api:
        assert api.health()["status"] == "ok"
        actuator = api.create_actuator("client campaign", "paper")["id"]
        session = api.upload_session(actuator, camp.session.to_dict())["id"]
        job = api.calibrate(session, {"method": "robust"}, wait=True, timeout=120)
        assert job["status"] == "succeeded" and job["result"]["quality"]["usable"]
        answer = api.inverse_kinematics(job["id"], [[0, 0, 564.124, 0, 0, 0]])
        assert answer["limits"] == "checked against the declared stroke and workspace"  # the notes come too
        legs = answer["leg_lengths"]
        back = api.forward_kinematics(job["id"], legs)
        np.testing.assert_allclose(back["poses"][0], [0, 0, 564.124, 0, 0, 0], atol=1e-8)
        held = api.upload_session(actuator, camp.validation.to_dict())["id"]
        assert api.validate(job["id"], held)["basis"] == "measured"
        assert api.history(actuator)[0]["validation_position_mm"] is not None
        assert "subcal_model" in api.model(job["id"], "yaml")
        assert api.model(job["id"])["home_height"] == 564.124  # parsed
        assert "<html" in api.report(job["id"]).lower()
        # every other capability, once each (app.client.OPERATIONS maps them all)
        assert api.metrics().startswith("#") and api.presets()[0]["name"]
        assert api.actuator(actuator)["id"] == actuator and any(a["id"] == actuator for a in api.actuators())
        assert {s["id"] for s in api.sessions(actuator)} >= {session, held}
        assert api.session(session)["document"]["samples"]
        assert api.calibration(job["id"])["status"] == "succeeded"
        assert len(api.design(actuator, samples=10, candidates=200)["poses"]) == 10
        with pytest.raises(SubcalError) as twice:  # the same samples are evidence once
            api.upload_session(actuator, camp.validation.to_dict())
        assert twice.value.status == 409 and f"session {held} " in twice.value.detail
        mid, truth = noise_for_level("mid", 3), camp.true_parameters
        day2 = simulate_campaign(paper.geometry, paper.workspace, mid, 40, seed=45, true_parameters=truth)
        again = api.upload_session(actuator, day2.session.to_dict())["id"]
        both = api.calibrate_sessions(actuator, [session, again], wait=True, timeout=120)
        assert both["status"] == "succeeded"
        assert "verdict" in api.drift(actuator, from_id=job["id"], to_id=both["id"], threshold_mm=1.0)
        assert api.validate(job["id"], session, in_sample=True)["in_sample"] is True
        assert api.update_actuator(actuator, required_accuracy_mm=0.05)["required_accuracy_mm"] == 0.05
        queued = api.calibrate(again, wait=False)["id"]
        cancelled = api.cancel_calibration(queued, "wrong options")["status"]
        assert cancelled == "cancelled" or api.calibration(queued)["status"] in ("succeeded", "failed")  # a race
        assert api.remove_session(held, "validated already")["erased"] is True  # its validation was replaced since
        assert api.changes(actuator)[-1]["kind"] == "actuator updated"
        from factors.collimation.simulate import simulate_collimation

        colli = api.fit_collimation(actuator, simulate_collimation(60, seed=46).data.to_dict())["id"]
        assert api.collimation(colli)["model"]["axes"] and api.collimations(actuator)[0]["id"] == colli
        assert "<html" in api.collimation_report(colli).lower()
        assert len(api.command_table(actuator, job["id"], colli, "20:80:30", "5")["rows"]) == 3
        try:
            api.inverse_kinematics(job["id"], [[0, 0, 0.564, 0, 0, 0]])
        except SubcalError as exc:
            assert exc.status == 422 and exc.field == "poses[0]" and "workspace" in exc.detail
        else:
            raise AssertionError("a pose in metres was commanded")
    with Subcal(server.url, "wrong-token") as bad:
        try:
            bad.actuators()
        except SubcalError as exc:
            assert exc.status == 401
        else:
            raise AssertionError("a wrong token was accepted")


def test_python_client_retries_a_full_queue(tmp_path):
    """503 with Retry-After is retried (here against a stub transport that is full twice)."""
    import httpx

    from app.client import Subcal

    answers = iter([503, 503, 202])

    def handler(request: httpx.Request) -> httpx.Response:
        status = next(answers)
        if status == 503:
            return httpx.Response(503, headers={"Retry-After": "0"}, json={"title": "Queue full", "detail": "x"})
        return httpx.Response(202, json={"id": 5, "status": "queued", "url": "/v1/calibrations/5"})

    with Subcal("http://stub", "t", backoff_s=0.01, transport=httpx.MockTransport(handler)) as api:
        assert api.calibrate(1, wait=False)["id"] == 5


def test_every_rest_operation_has_a_client_method():
    import tempfile

    from app.client import OPERATIONS, Subcal
    from app.core.config import Settings
    from app.main import create_app

    spec = create_app(Settings(data_dir=tempfile.mkdtemp(), run_workers=False)).openapi()
    operations = {op["operationId"] for ops in spec["paths"].values() for op in ops.values()}
    assert operations == set(OPERATIONS), operations ^ set(OPERATIONS)
    assert all(callable(getattr(Subcal, method, None)) for method in OPERATIONS.values())
