"""A bounded local load test (loopback, fixed duration): zero 5xx, zero lost jobs."""

from __future__ import annotations

import os

import pytest

from benchmarks.local_server import Server
from benchmarks.service import load_test
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

pytestmark = pytest.mark.slow

SECONDS = float(os.environ.get("SUBCAL_LOAD_SECONDS", "20"))  # bench service runs the long one


def test_mixed_load_loses_nothing(tmp_path):
    paper = PRESETS["paper"]
    doc = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), seed=8).session.to_dict()
    srv = Server(tmp_path, SUBCAL_LOG_LEVEL="WARNING").start()
    try:
        with srv.client() as c:
            actuator = c.post("/v1/actuators", json={"name": "load", "geometry": "paper"}).json()["id"]
        r = load_test(srv, actuator, doc, clients=50, seconds=SECONDS)
    finally:
        srv.stop()
    assert r["client_errors"] == []
    assert r["server_errors"] == 0, r["statuses"]
    assert r["jobs_lost"] == 0 and r["jobs_unfinished"] == 0
    # the bounds of the 60 s run (50 jobs, 1,000 requests) scaled to the duration
    assert r["jobs_submitted"] > 0.8 * SECONDS and r["requests"] > 16 * SECONDS
