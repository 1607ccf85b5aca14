"""The persistent job queue: its limit holds under concurrent submissions; a job restarted through no fault of
its own keeps its attempts; recovery respects the attempt limit."""

from __future__ import annotations

import threading

from benchmarks.local_server import Server
from kinematics.geometry import PRESETS
from tests.app.live import paper_session_doc, upload

PAPER = PRESETS["paper"]


def test_the_queue_limit_holds_under_concurrent_submissions(tmp_path):
    server = Server(tmp_path, SUBCAL_RUN_WORKERS="false", SUBCAL_QUEUE_LIMIT="3").start()
    try:
        with server.client() as c:
            a = c.post("/v1/actuators", json={"name": "queue", "geometry": "paper"}).json()["id"]
            sid = upload(c, a, paper_session_doc()).json()["id"]
        statuses = []
        lock = threading.Lock()

        def submit():
            with server.client() as c:
                code = c.post(f"/v1/sessions/{sid}/calibrations").status_code
            with lock:
                statuses.append(code)

        threads = [threading.Thread(target=submit) for _ in range(20)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        with server.client() as c:
            queued = len(c.get(f"/v1/actuators/{a}/calibrations").json())
        assert statuses.count(202) == 3 == queued and statuses.count(503) == 17, statuses
    finally:
        server.stop()


def test_an_innocent_job_keeps_its_attempts_and_recovery_respects_the_limit(tmp_path):
    from app.db.models import Actuator, Base, CalibrationJob, MeasurementSession
    from app.db.session import make_engine, make_sessionmaker
    from app.jobs import queue

    engine = make_engine(f"sqlite:///{tmp_path / 'q.db'}")
    Base.metadata.create_all(engine)
    factory = make_sessionmaker(engine)
    with factory() as db:
        db.add(Actuator(id=1, name="a", geometry={}))
        db.commit()
        db.add(MeasurementSession(id=1, actuator_id=1, content_type="x", raw="", document={}, n_samples=0))
        db.commit()
        db.add_all([CalibrationJob(session_id=1, actuator_id=1, status="queued", options={}) for _ in range(2)])
        db.commit()
    innocent = queue.claim_next(factory, "w")
    for _ in range(5):  # five pool restarts caused by another job
        queue.release(factory, innocent.id, "w", "pool restarted", count_attempt=False)
        innocent = queue.claim_next(factory, "w")
    with factory() as db:
        assert db.get(CalibrationJob, innocent.id).attempts == 1
        other = db.get(CalibrationJob, 2)
        other.status, other.attempts = "running", queue.MAX_ATTEMPTS
        db.commit()
    queue.requeue_stale(factory, 30.0, everything=True)
    with factory() as db:
        assert db.get(CalibrationJob, 2).status == "failed"
        assert db.get(CalibrationJob, innocent.id).status == "queued"
