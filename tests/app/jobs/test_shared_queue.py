"""With PostgreSQL, several `subcal worker` processes share the queue (SKIP LOCKED claims).

In its own module so that no other test's server is attached to the database.
"""

from __future__ import annotations

import os

import pytest

from benchmarks.local_server import Server, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign
from tests.app.api.test_service_e2e import _actuator, _reset_postgres


@pytest.mark.skipif(not os.environ.get("SUBCAL_TEST_DATABASE_URL"), reason="needs PostgreSQL")
def test_several_workers_share_the_postgresql_queue(tmp_path):
    import subprocess
    import sys

    from sqlalchemy import create_engine, text

    url = os.environ["SUBCAL_TEST_DATABASE_URL"]
    _reset_postgres(url)
    import time

    api = Server(tmp_path, database_url=url, SUBCAL_RUN_WORKERS="false").start()
    env = {**os.environ, "SUBCAL_DATABASE_URL": url, "SUBCAL_DATA_DIR": str(tmp_path), "SUBCAL_WORKERS": "1"}
    logs = [tmp_path / f"worker{k}.log" for k in range(2)]
    workers = []
    try:  # the server and the workers are stopped whatever fails from here (a failed start included)
        for log in logs:
            workers.append(
                subprocess.Popen(
                    [sys.executable, "-m", "app", "worker"], env=env, stdout=subprocess.DEVNULL, stderr=log.open("w")
                )
            )
        deadline = time.monotonic() + 60
        while not all("ready" in log.read_text() for log in logs):
            assert time.monotonic() < deadline, "workers did not start"
            time.sleep(0.2)
        with api.client() as c:
            actuator = _actuator(c, "shared-queue")
            paper = PRESETS["paper"]
            big = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=600, seed=2)
            sid = c.post(f"/v1/actuators/{actuator}/sessions", json=big.session.to_dict()).json()["id"]
            urls = [c.post(f"/v1/sessions/{sid}/calibrations").json()["url"] for _ in range(12)]
            assert all(wait_for_job(c, u)["status"] == "succeeded" for u in urls)
        engine = create_engine(url)
        with engine.connect() as conn:
            rows = conn.execute(text("SELECT worker_id, attempts FROM calibrations")).all()
        engine.dispose()
        assert len(rows) == 12 and all(a == 1 for _, a in rows)  # each job claimed exactly once
        assert len({w for w, _ in rows}) == 2  # both workers took jobs
    finally:
        for w in workers:
            w.terminate()
            w.wait(timeout=20)
        api.stop()
