"""Limits (queue, body, samples, time) and security properties of a running server."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.local_server import TOKEN, Server, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign


def _doc(n, seed=1):
    p = PRESETS["paper"]
    return simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=n, seed=seed).session.to_dict()


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    with Server(
        tmp_path_factory.mktemp("limits"),
        SUBCAL_RUN_WORKERS="false",
        SUBCAL_QUEUE_LIMIT="2",
        SUBCAL_MAX_SAMPLES="60",
        SUBCAL_MAX_BODY_BYTES="200000",
    ) as srv:
        yield srv


def test_full_queue_answers_503_with_retry_after(limited):
    with limited.client() as c:
        a = c.post("/v1/actuators", json={"name": "q", "geometry": "paper"}).json()["id"]
        sid = c.post(f"/v1/actuators/{a}/sessions", json=_doc(50)).json()["id"]
        assert c.post(f"/v1/sessions/{sid}/calibrations").status_code == 202
        assert c.post(f"/v1/sessions/{sid}/calibrations").status_code == 202
        r = c.post(f"/v1/sessions/{sid}/calibrations")
        assert r.status_code == 503 and r.headers["retry-after"] == "10"
        assert r.headers["content-type"].startswith("application/problem+json")
        assert len(c.get(f"/v1/actuators/{a}/calibrations").json()) == 2


def test_sample_and_body_limits(limited):
    with limited.client() as c:
        a = c.post("/v1/actuators", json={"name": "big", "geometry": "paper"}).json()["id"]
        r = c.post(f"/v1/actuators/{a}/sessions", json=_doc(61))
        assert r.status_code == 422 and "limit of 60" in r.json()["detail"] and r.json()["field"] == "samples"
        r = c.post(f"/v1/actuators/{a}/sessions", content=b"x" * 300_000, headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["title"] == "Payload too large"
        assert c.get(f"/v1/actuators/{a}/sessions").json() == []


def test_cors_is_off_by_default(limited):
    with limited.client() as c:
        r = c.options("/v1/presets", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "GET"})
        assert "access-control-allow-origin" not in r.headers
        r = c.get("/v1/presets", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in r.headers


def test_token_is_never_logged(limited):
    with limited.client() as c:
        c.get("/v1/presets")
    with limited.client(token="wrong-token-attempt") as c:
        c.get("/v1/presets")
    limited.log.flush()
    text = Path(limited.log.name).read_text()
    assert "request" in text  # requests are logged ...
    assert TOKEN not in text and "wrong-token-attempt" not in text  # ... tokens are not


def test_job_time_limit_fails_the_job_and_keeps_serving(tmp_path):
    srv = Server(tmp_path, SUBCAL_JOB_TIMEOUT_S="0.2", SUBCAL_WORKERS="1").start()
    try:
        with srv.client() as c:
            a = c.post("/v1/actuators", json={"name": "slow", "geometry": "paper"}).json()["id"]
            sid = c.post(f"/v1/actuators/{a}/sessions", json=_doc(4000)).json()["id"]
            job = wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"], timeout=120)
            assert job["status"] == "failed"
            assert "time limit of 0.2 s" in job["error"]["detail"]
            assert c.get("/health").json()["status"] == "ok"
    finally:
        srv.stop()


def test_generated_token_file_is_private(tmp_path):
    import os
    import stat

    from app.core.security import load_or_create_token

    token = load_or_create_token(tmp_path, None)
    mode = stat.S_IMODE(os.stat(tmp_path / "api_token").st_mode)
    assert mode == 0o600 and len(token) >= 32
    assert load_or_create_token(tmp_path, None) == token  # generated once


def test_chunked_bodies_over_the_limit_are_413_everywhere(live, live_actuator):
    from tests.app.conftest import LIVE_MAX_BODY

    def chunks():
        for _ in range(LIVE_MAX_BODY // 10_000 + 5):
            yield b" " * 10_000

    with live.client() as c:
        for path in (f"/v1/actuators/{live_actuator}/sessions", "/v1/actuators", "/v1/sessions/1/calibrations"):
            r = c.post(path, content=chunks(), headers={"content-type": "application/json"})
            assert r.status_code == 413, (path, r.status_code, r.text)
        assert c.get("/health").status_code == 200
