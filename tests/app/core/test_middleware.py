"""The service's middleware, in-process: a string that is not valid Unicode refused at the door (422 naming the
field, nothing stored), one stored before anyway rendered rather than a 500, ``nosniff`` on every answer,
``HEAD`` wherever ``GET`` is. Each failed on the main of 2026-12-18 (201 then 500 on every load; no nosniff on
JSON; ``HEAD /docs`` 405)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.api.deps import get_token, wake_dispatcher
from app.core.config import Settings
from app.core.formats import unencodable_path
from app.db import crud
from app.db.models import MeasurementSession
from app.main import create_app
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused"))
    app.dependency_overrides[get_token] = lambda: "t"
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    with TestClient(app, headers={"Authorization": "Bearer t"}) as c:
        yield c


@pytest.fixture(scope="module")
def session_doc():
    p = PRESETS["paper"]
    return simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=20, seed=4).session.to_dict()


def test_the_first_unencodable_string_is_named_by_its_json_path():
    assert unencodable_path({"a": [1, {"b": "ok"}, {"c": "\ud800"}]}) == "a[2].c"
    assert unencodable_path({"metadata": {"\udfff": 1}}) == "metadata"
    assert unencodable_path({"fine": ["\U0001f600", "é"]}) is None
    deep = current = {}
    for _ in range(5000):  # iterative: no recursion limit
        current["x"] = {}
        current = current["x"]
    current["y"] = "\ud800"
    assert unencodable_path(deep).endswith(".y")


@pytest.mark.parametrize(
    ("where", "field"),
    [("metadata", "metadata.name"), ("name", "name")],
)
def test_a_lone_surrogate_is_refused_at_upload_naming_the_field(client, session_doc, where, field):
    raw_name = '"\\ud800"'
    if where == "name":
        body = '{"name": ' + raw_name + ', "geometry": "paper"}'
        r = client.post("/v1/actuators", content=body, headers={"content-type": "application/json"})
    else:
        actuator = client.post("/v1/actuators", json={"name": "s", "geometry": "paper"}).json()["id"]
        text = json.dumps({**session_doc, "metadata": {"name": "PLACEHOLDER"}}).replace('"PLACEHOLDER"', raw_name)
        r = client.post(
            f"/v1/actuators/{actuator}/sessions", content=text, headers={"content-type": "application/json"}
        )
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field and "Unicode" in r.json()["detail"]
    with client.app.state.sessionmaker() as db:
        assert db.scalar(select(func.count()).select_from(MeasurementSession)) == 0


def test_a_surrogate_stored_earlier_still_renders(client, session_doc):
    actuator = client.post("/v1/actuators", json={"name": "old", "geometry": "paper"}).json()["id"]
    document = {**session_doc, "metadata": {"name": "bad \ud800 name"}}
    with client.app.state.sessionmaker() as db:  # as an older version stored it
        stored = crud.create_session(db, actuator, "application/json", "{}", document, 20, {"name": "bad \ud800"})
    for path in (f"/v1/sessions/{stored.id}", f"/v1/actuators/{actuator}/sessions", f"/ui/actuators/{actuator}", "/ui"):
        r = client.get(path)
        assert r.status_code == 200, (path, r.status_code, r.text[:200])


def test_every_answer_says_nosniff_and_head_answers_where_get_does(client):
    for path in ("/health", "/v1/presets", "/openapi.json"):
        assert client.get(path).headers["x-content-type-options"] == "nosniff", path
    assert client.post("/v1/actuators", json={}).headers["x-content-type-options"] == "nosniff"
    for path in ("/docs", "/health", "/v1/presets"):
        head, get = client.head(path), client.get(path)
        assert head.status_code == get.status_code == 200, path
        assert head.content == b"" and head.headers["content-type"] == get.headers["content-type"]


def test_drift_of_a_calibration_with_itself_is_refused(client):
    actuator = client.post("/v1/actuators", json={"name": "d", "geometry": "paper"}).json()["id"]
    r = client.get(f"/v1/actuators/{actuator}/drift", params={"from_id": 1, "to_id": 1})
    assert r.status_code == 422 and r.json()["field"] == "from_id", r.text


def test_a_body_with_more_values_than_the_sample_limit_is_refused_before_it_is_parsed(tmp_path):
    import tracemalloc

    from app.core.middleware import values_for

    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused", max_samples=1000))
    app.dependency_overrides[get_token] = lambda: "t"
    with TestClient(app, headers={"Authorization": "Bearer t"}) as c:
        actuator = c.post("/v1/actuators", json={"name": "values", "geometry": "paper"}).json()["id"]
        body = b"[" + b"1.5," * (2 * values_for(1000)) + b"1]"  # 1.5 MB of floats, twice the bound
        tracemalloc.start()
        r = c.post(f"/v1/actuators/{actuator}/sessions", content=body, headers={"content-type": "application/json"})
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert r.status_code == 413 and "sample limit" in r.json()["detail"], r.text  # was a 422 after parsing it
    # the body's bytes are held a few times (client, chunks, join); its ~190,000 floats parsed would add ~15 MB
    assert peak < 6 * len(body), (peak, len(body))


def test_a_streamed_body_of_too_many_values_is_refused_before_the_rest_is_read():
    """The comma count is kept chunk by chunk: the 413 comes once the bound is passed, the rest never read."""
    import asyncio

    from app.core.middleware import BodyLimitMiddleware

    chunk = b"1.5," * 16_384  # 64 KiB, 16,384 values
    n_chunks, bound = 1000, 100_000  # a 64 MiB body; the bound passed in the seventh chunk
    received, sent = [], []

    async def receive():
        received.append(1)
        return {"type": "http.request", "body": chunk, "more_body": len(received) < n_chunks}

    async def send(message):
        sent.append(message)

    async def app(scope, receive, send):
        raise AssertionError("the app must not see the body")

    middleware = BodyLimitMiddleware(app, max_bytes=100 * 1024 * 1024, max_values=bound)
    scope = {"type": "http", "path": "/v1/actuators/1/sessions", "headers": [(b"content-type", b"application/json")]}
    asyncio.run(middleware(scope, receive, send))
    assert sent[0]["status"] == 413
    assert len(received) == bound // 16_384 + 1, len(received)  # was all 1,000 chunks (64 MiB held) before the 413


def test_a_wide_csv_export_is_not_taken_for_a_body_of_too_many_values(tmp_path):
    from app.core.middleware import values_for

    p = PRESETS["paper"]
    session = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=600, seed=6).session
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused", max_samples=600))
    app.dependency_overrides[get_token] = lambda: "t"
    extra = [f"channel {k}" for k in range(150)]  # a tracker export with many columns besides ours
    rows = [",".join(["l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "roll", "pitch", "yaw", *extra])]
    for legs, pose in zip(session.leg_lengths, session.poses, strict=True):
        values = [*legs, *pose[:3], *np.rad2deg(pose[3:])]
        rows.append(",".join(f"{v:.10f}" for v in values) + "," + ",".join("0" for _ in extra))
    body = ("\n".join(rows) + "\n").encode()
    assert body.count(b",") > values_for(600)  # more commas than a JSON body of 600 samples may have
    with TestClient(app, headers={"Authorization": "Bearer t"}) as c:
        actuator = c.post("/v1/actuators", json={"name": "wide", "geometry": "paper"}).json()["id"]
        r = c.post(
            f"/v1/actuators/{actuator}/sessions",
            params={"position_mm": 0.0167, "orientation_deg": 0.00167},
            content=body,
            headers={"content-type": "text/csv"},
        )
    assert r.status_code == 201, r.text[:300]
