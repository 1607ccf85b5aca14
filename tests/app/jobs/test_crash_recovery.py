"""SIGKILL the server while jobs are queued and running; nothing is lost or duplicated."""

from __future__ import annotations

import sqlite3
import time

from benchmarks.local_server import Server, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign


def test_sigkill_with_jobs_in_flight(tmp_path):
    paper = PRESETS["paper"]
    session_doc = simulate_campaign(
        paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=1500, seed=5
    ).session.to_dict()
    halves = [{**session_doc, "samples": session_doc["samples"][k::2]} for k in (0, 1)]  # two sessions, 750 each
    srv = Server(tmp_path, SUBCAL_WORKERS="1").start()
    try:
        with srv.client() as c:
            actuator = c.post("/v1/actuators", json={"name": "crash", "geometry": "paper"}).json()["id"]
            sessions = [c.post(f"/v1/actuators/{actuator}/sessions", json=half).json()["id"] for half in halves]
            jobs = [c.post(f"/v1/sessions/{sessions[k % 2]}/calibrations").json()["url"] for k in range(6)]
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and c.get(jobs[0]).json()["status"] != "running":
                time.sleep(0.02)
            statuses = [c.get(u).json()["status"] for u in jobs]
    finally:  # the kill is the test; whatever failed above must not leave the server running
        srv.kill()
    assert "running" in statuses and "queued" in statuses, statuses

    srv.start()
    try:
        with srv.client() as c:
            final = [wait_for_job(c, u, timeout=180) for u in jobs]
            for job in final:
                assert job["status"] in ("succeeded", "failed")
                if job["status"] == "failed":
                    assert job["error"]["detail"]
            assert sum(j["status"] == "succeeded" for j in final) == len(final)
            assert [s["id"] for s in c.get(f"/v1/actuators/{actuator}/sessions").json()] == sorted(
                sessions, reverse=True
            )
            history = c.get(f"/v1/actuators/{actuator}/calibrations").json()
            assert sorted(h["id"] for h in history) == sorted(j["id"] for j in final)  # none lost, none duplicated
    finally:
        srv.stop()
    with sqlite3.connect(tmp_path / "subcal.db") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert db.execute("SELECT count(*) FROM calibrations").fetchone()[0] == 6
        assert db.execute("SELECT count(*) FROM sessions").fetchone()[0] == 2
