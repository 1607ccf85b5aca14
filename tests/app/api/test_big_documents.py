"""Big documents never pass through one JSON call in the API process (app/jobs/interactive.py ``by_size``,
app/services/stored_sessions.py, app/db/crud.py ``session_text``): such a call holds the GIL for most of a second
at 100,000 samples and stalled ``/health`` 0.7-1.3 s on the main of 2026-12-24 (BENCHMARKS.md "production").
Uploading, reading, calibrating (one session and several) and finishing a campaign of a session above
``IN_PROCESS_BYTES`` leave every JSON call of the API process small; the pool does the big ones."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from app.api.deps import get_interactive, get_token, wake_dispatcher
from app.core.config import Settings
from app.jobs.interactive import IN_PROCESS_BYTES
from app.main import create_app
from tests.app.live import paper_session_doc

N = 5000  # ~1.4 MB of Session JSON: above IN_PROCESS_BYTES


class GuardedPool:
    """Runs pool work in-process, outside the guard (``inside`` while it runs); records the work's names."""

    def __init__(self):
        self.calls, self.inside = [], False

    async def run(self, fn, *args, timeout_s=120.0, lane="heavy"):
        self.calls.append(fn.__name__)
        self.inside = True
        try:
            return fn(*args)
        finally:
            self.inside = False

    async def report(self, result, previous, context=None, timeout_s=120.0):
        from app.jobs.interactive import render_report_document

        return await self.run(render_report_document, result, previous, context)


@pytest.fixture
def guarded(tmp_path, monkeypatch):
    """(client, pool, sizes): ``sizes`` gets the length of every JSON text the API process parses or writes."""
    pool, sizes = GuardedPool(), []
    loads, dumps = json.loads, json.dumps

    def guarded_loads(text, *args, **kwargs):
        if not pool.inside:
            sizes.append(len(text))
        return loads(text, *args, **kwargs)

    def guarded_dumps(value, *args, **kwargs):
        out = dumps(value, *args, **kwargs)
        if not pool.inside:
            sizes.append(len(out))
        return out

    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused-real-token"))
    app.dependency_overrides[get_token] = lambda: "t"
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    app.dependency_overrides[get_interactive] = lambda: pool
    with TestClient(app, headers={"Authorization": "Bearer t"}) as c:
        monkeypatch.setattr(json, "loads", guarded_loads)
        monkeypatch.setattr(json, "dumps", guarded_dumps)
        yield c, pool, sizes


def test_a_big_session_is_uploaded_read_and_calibrated_without_a_big_json_call_in_the_api_process(guarded):
    c, pool, sizes = guarded
    actuator = c.post("/v1/actuators", json={"name": "big", "geometry": "paper"}).json()["id"]
    texts = [json.dumps(paper_session_doc(N, seed=seed)) for seed in (31, 32)]
    assert min(map(len, texts)) > IN_PROCESS_BYTES
    headers = {"content-type": "application/json"}
    sizes.clear()
    first, second = (c.post(f"/v1/actuators/{actuator}/sessions", content=t, headers=headers) for t in texts)
    ids = [first.json()["id"], second.json()["id"]]
    read = c.get(f"/v1/sessions/{ids[0]}")
    one = c.post(f"/v1/sessions/{ids[0]}/calibrations", json={})
    both = c.post(f"/v1/actuators/{actuator}/calibrations", json={"sessions": ids})
    in_api = list(sizes)  # what follows is the test's own parsing
    assert [r.status_code for r in (first, second, read, one, both)] == [201, 201, 200, 202, 202]
    sent, document = json.loads(texts[0]), read.json()["document"]
    assert [s["leg_lengths"] for s in document["samples"]] == [s["leg_lengths"] for s in sent["samples"]]
    assert document["metadata"] == sent["metadata"] and read.json()["n_samples"] == N
    assert pool.calls == ["prepare_upload", "prepare_upload", "check_sessions"]
    assert max(in_api) < IN_PROCESS_BYTES / 10, sorted(in_api)[-3:]  # was the whole document, 1.4 MB, many times


def test_a_big_campaign_finishes_without_a_big_json_call_in_the_api_process(guarded):
    c, pool, sizes = guarded
    doc = paper_session_doc(N, seed=33)
    actuator = c.post("/v1/actuators", json={"name": "big campaign", "geometry": "paper"}).json()["id"]
    body = {"target_position_mm": 1e-4, "max_poses": N, "noise": doc["noise"]}
    campaign = c.post(f"/v1/actuators/{actuator}/campaigns", json=body).json()["id"]
    sizes.clear()
    for k in range(0, N, 1000):
        post = c.post(f"/v1/campaigns/{campaign}/measurements", json={"samples": doc["samples"][k : k + 1000]})
        assert post.status_code == 200
    finished = c.post(f"/v1/campaigns/{campaign}/finish")
    in_api = list(sizes)
    assert finished.status_code == 202, finished.text
    assert pool.calls[-1] == "finished_session"
    # the posts themselves carry 1,000 samples (~280 kB) each; nothing of the campaign's whole size
    assert max(in_api) < IN_PROCESS_BYTES / 3, sorted(in_api)[-3:]


class InlinePool:
    """Stands in for the solver processes: runs ``solve`` at once, recording what it was handed."""

    def __init__(self, guard: GuardedPool):
        self.handed, self.guard = [], guard

    def submit(self, fn, *args):
        from concurrent.futures import Future

        self.handed.append(args[0])
        future = Future()
        self.guard.inside = True  # the solver process's own work
        try:
            future.set_result(fn(*args))
        finally:
            self.guard.inside = False
        return future


def test_the_dispatcher_hands_stored_text_to_the_solver_and_the_result_is_stored_and_read_as_text(guarded):
    """The session's document goes to the solver process as the text stored and its Result comes back as text:
    the dispatcher thread of the API process parses and writes neither (it did both, a 60 MB result at 100k),
    and ``GET /v1/calibrations/{id}`` sends the stored text (it parsed, validated and serialised it again), and
    the report's cache key hashes the stored text (it serialised the whole Result on the event loop)."""
    from app.jobs.dispatcher import Dispatcher

    c, guard, sizes = guarded
    actuator = c.post("/v1/actuators", json={"name": "dispatched", "geometry": "paper"}).json()["id"]
    session = c.post(f"/v1/actuators/{actuator}/sessions", json=paper_session_doc(60, seed=34)).json()["id"]
    job = c.post(f"/v1/sessions/{session}/calibrations", json={}).json()["id"]
    dispatcher = Dispatcher(c.app.state.settings, c.app.state.sessionmaker)
    dispatcher._pool = InlinePool(guard)
    sizes.clear()
    dispatcher._fill()
    dispatcher._collect()
    in_dispatcher = list(sizes)
    sizes.clear()
    read = c.get(f"/v1/calibrations/{job}")
    report = c.get(f"/v1/calibrations/{job}/report")
    in_read = list(sizes)
    assert report.status_code == 200 and "<html" in report.text.lower()
    assert isinstance(dispatcher._pool.handed[0], str)  # the stored text, parsed in the solver process
    calibration = read.json()
    assert calibration["status"] == "succeeded" and len(calibration["result"]["samples"]) == 60
    result_bytes = len(json.dumps(calibration["result"]))
    assert all(size < result_bytes / 4 for size in in_dispatcher), (sorted(in_dispatcher)[-3:], result_bytes)
    assert all(size < result_bytes / 4 for size in in_read), (sorted(in_read)[-3:], result_bytes)  # sent as stored
