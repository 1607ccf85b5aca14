"""Storage faults answer what they are, never a 500 or a half-written record: a database locked by another
process answers 503 with Retry-After within the configured lock timeout, a full disk answers 507, and once
the fault clears the same request succeeds with exactly one record stored. On the main of 2026-12-18 a
write lock held by another process made writes hang 31 s and then answer 500, and a full disk 500."""

from __future__ import annotations

import sqlite3
import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select

from app.api.deps import get_token, wake_dispatcher
from app.core.config import Settings
from app.db.models import Actuator, MeasurementSession
from app.main import create_app
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

LOCK_TIMEOUT_S = 1.0


@pytest.fixture
def client(tmp_path):
    settings = Settings(data_dir=tmp_path, run_workers=False, api_token="unused", db_lock_timeout_s=LOCK_TIMEOUT_S)
    app = create_app(settings)
    app.dependency_overrides[get_token] = lambda: "t"
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    with TestClient(app, headers={"Authorization": "Bearer t"}) as c:
        c.db_file = tmp_path / "subcal.db"
        yield c


def _count(client, model) -> int:
    with client.app.state.sessionmaker() as db:
        return int(db.scalar(select(func.count()).select_from(model)))


def test_a_database_locked_by_another_process_answers_503_within_the_lock_timeout(client):
    other = sqlite3.connect(client.db_file, timeout=0, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")  # another process holds the write lock
    try:
        t0 = time.monotonic()
        r = client.post("/v1/actuators", json={"name": "locked", "geometry": "paper"})
        waited = time.monotonic() - t0
        assert r.status_code == 503, r.text
        assert r.headers["retry-after"] and "locked" in r.json()["detail"]
        assert waited < 5 * LOCK_TIMEOUT_S + 5  # bounded: the lock timeout, not SQLite's old 30 s
        assert client.get("/health").status_code == 200  # reads still answer
    finally:
        other.execute("ROLLBACK")
        other.close()
    assert _count(client, Actuator) == 0  # nothing half-written
    assert client.post("/v1/actuators", json={"name": "locked", "geometry": "paper"}).status_code == 201
    assert _count(client, Actuator) == 1


def test_a_full_disk_answers_507_and_nothing_is_stored(client):
    actuator = client.post("/v1/actuators", json={"name": "full", "geometry": "paper"}).json()["id"]
    p = PRESETS["paper"]
    session = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=400, seed=1).session
    engine = client.app.state.engine

    def no_new_pages(dbapi_connection, _record):  # SQLITE_FULL on the next page, as a full disk gives
        pages = dbapi_connection.execute("PRAGMA page_count").fetchone()[0]
        dbapi_connection.execute(f"PRAGMA max_page_count = {pages}")

    event.listen(engine, "connect", no_new_pages)
    engine.dispose()
    try:
        r = client.post(f"/v1/actuators/{actuator}/sessions", json=session.to_dict())
        assert r.status_code == 507, r.text
        assert "disk is full" in r.json()["detail"]
        r = client.post("/v1/actuators", json={"name": "x" * 200, "geometry": "paper"})
        assert r.status_code in (201, 507)  # a small row may still fit in a free page
    finally:
        event.remove(engine, "connect", no_new_pages)
        engine.dispose()
    assert _count(client, MeasurementSession) == 0
    r = client.post(f"/v1/actuators/{actuator}/sessions", json=session.to_dict())
    assert r.status_code == 201, r.text
    assert _count(client, MeasurementSession) == 1
