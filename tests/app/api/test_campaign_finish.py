"""Finishing a live campaign is one state change: the campaign marked finished, its session stored and its
calibration queued, in one transaction. Two finishes racing on two API processes (one SQLite file, and
PostgreSQL when ``SUBCAL_TEST_DATABASE_URL`` is set) give exactly one 202 and one 409 naming the calibration;
a full queue answers 503 and stores nothing; too few samples are refused before anything is stored. The race
stored two sessions and two jobs (one answer a 500) on the main of 2026-12-18, in 4 of 4 tries."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update

from app.api.deps import get_token, wake_dispatcher
from app.core.config import Settings
from app.db.models import CalibrationJob, MeasurementSession
from app.main import create_app
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.rotations import poses_deg_to_rad
from kinematics.simulate import noise_for_level, simulate_campaign
from tests.app.live import race

NOISE = noise_for_level("mid")
PAPER = PRESETS["paper"].geometry
TRIES = 4


def measured(next_poses_deg, seed: int) -> list[dict]:
    """The nominal machine reaching the poses, read with the declared noise (mm, deg)."""
    poses = np.array(next_poses_deg, float)
    legs = leg_lengths(PAPER, poses_deg_to_rad(poses))
    rng = np.random.default_rng(seed)
    read = poses + rng.standard_normal(poses.shape) * np.r_[[NOISE.position_mm] * 3, [NOISE.orientation_deg] * 3]
    return [{"leg_lengths": l.tolist(), "pose": p.tolist()} for l, p in zip(legs, read, strict=True)]


def ready_campaign(c, actuator: int, seed: int) -> int:
    """A campaign whose first design is measured: enough samples to finish."""
    started = c.post(
        f"/v1/actuators/{actuator}/campaigns",
        json={"noise": NOISE.to_dict(), "target_position_mm": 0.01, "max_poses": 60},
    )
    assert started.status_code == 201, started.text
    campaign = started.json()
    posted = c.post(
        f"/v1/campaigns/{campaign['id']}/measurements",
        json={"samples": measured(campaign["answer"]["next_poses"], seed)},
    )
    assert posted.status_code == 200, posted.text
    return campaign["id"]


def _counts(c, actuator: int) -> tuple[int, int]:
    sessions = c.get(f"/v1/actuators/{actuator}/sessions").json()
    calibrations = c.get(f"/v1/actuators/{actuator}/calibrations").json()
    return len(sessions), len(calibrations)


def test_two_finishes_racing_on_two_processes_store_one_session_and_one_job(two_servers):
    a, b = two_servers
    with a.client() as ca, b.client() as cb:
        actuator = ca.post("/v1/actuators", json={"name": f"race-{a.port}", "geometry": "paper"}).json()["id"]
        for attempt in range(TRIES):
            campaign = ready_campaign(ca, actuator, seed=attempt)
            before = _counts(ca, actuator)
            finish = f"/v1/campaigns/{campaign}/finish"
            won, lost = race([lambda c=c, finish=finish: c.post(finish) for c in (ca, cb)])
            assert (won.status_code, lost.status_code) == (202, 409), (won.text, lost.text)
            won, lost = won.json(), lost.json()
            assert f"/v1/calibrations/{won['id']}" in lost["detail"], lost
            assert _counts(ca, actuator) == (before[0] + 1, before[1] + 1)
            read = ca.get(f"/v1/campaigns/{campaign}").json()
            assert read["status"] == "finished"


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, queue_limit=1, api_token="unused"))
    app.dependency_overrides[get_token] = lambda: "t"
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    with TestClient(app, headers={"Authorization": "Bearer t"}) as c:
        yield c


def _rows(client, model) -> int:
    with client.app.state.sessionmaker() as db:
        return int(db.scalar(select(func.count()).select_from(model)))


def test_a_finish_refused_by_a_full_queue_stores_nothing_and_a_retry_stores_one_session(client):
    actuator = client.post("/v1/actuators", json={"name": "full", "geometry": "paper"}).json()["id"]
    campaign = ready_campaign(client, actuator, seed=11)
    session = simulate_campaign(PAPER, PRESETS["paper"].workspace, NOISE, n_samples=20, seed=5).session
    other = client.post(f"/v1/actuators/{actuator}/sessions", json=session.to_dict())
    assert other.status_code == 201, other.text
    assert client.post(f"/v1/sessions/{other.json()['id']}/calibrations").status_code == 202  # the queue is full
    sessions, jobs = _rows(client, MeasurementSession), _rows(client, CalibrationJob)
    for _ in range(2):
        refused = client.post(f"/v1/campaigns/{campaign}/finish")
        assert refused.status_code == 503 and "Retry-After" in refused.headers, refused.text
    assert (_rows(client, MeasurementSession), _rows(client, CalibrationJob)) == (sessions, jobs)
    assert client.get(f"/v1/campaigns/{campaign}").json()["status"] != "finished"
    with client.app.state.sessionmaker() as db:  # the queued job ends: room in the queue again
        db.execute(update(CalibrationJob).values(status="failed"))
        db.commit()
    assert client.post(f"/v1/campaigns/{campaign}/finish").status_code == 202
    assert (_rows(client, MeasurementSession), _rows(client, CalibrationJob)) == (sessions + 1, jobs + 1)
    again = client.post(f"/v1/campaigns/{campaign}/finish")
    assert again.status_code == 409 and "finished already" in again.json()["detail"]


def test_finishing_with_too_few_samples_is_refused_saying_how_many_more(client):
    actuator = client.post("/v1/actuators", json={"name": "few", "geometry": "paper"}).json()["id"]
    started = client.post(
        f"/v1/actuators/{actuator}/campaigns", json={"noise": NOISE.to_dict(), "target_position_mm": 0.01}
    ).json()
    first = started["answer"]["next_poses"][:5]
    assert (
        client.post(f"/v1/campaigns/{started['id']}/measurements", json={"samples": measured(first, 1)}).status_code
        == 200
    )
    sessions = _rows(client, MeasurementSession)
    refused = client.post(f"/v1/campaigns/{started['id']}/finish")
    assert refused.status_code == 422, refused.text
    assert refused.json()["field"] == "samples" and "5 samples measured" in refused.json()["detail"]
    assert "measure 4 more" in refused.json()["detail"]  # 42 unknowns + 10 redundant: 9 samples
    assert _rows(client, MeasurementSession) == sessions


def test_a_campaign_finished_already_refuses_more_measurements_with_409(client):
    actuator = client.post("/v1/actuators", json={"name": "closed", "geometry": "paper"}).json()["id"]
    campaign = ready_campaign(client, actuator, seed=2)
    assert client.post(f"/v1/campaigns/{campaign}/finish").status_code == 202
    late = client.post(
        f"/v1/campaigns/{campaign}/measurements", json={"samples": measured([[0, 0, 564.124, 0, 0, 0]], 3)}
    )
    assert late.status_code == 409 and "finished already" in late.json()["detail"]
