"""Hardening round 3: every finding replayed (one test per item; each failed on the main of 2026-12-14)."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api.deps import get_interactive, get_token, wake_dispatcher
from app.core.config import Settings
from app.main import create_app
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign
from tests.local_server import TOKEN, Server, _children

PAPER = PRESETS["paper"]


def _rss_mib(pid: int) -> float:
    line = next(x for x in Path(f"/proc/{pid}/status").read_text().splitlines() if x.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("hardening3"), SUBCAL_WORKERS="1", SUBCAL_HEADER_TIMEOUT_S="2").start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def actuator(srv):
    with srv.client() as c:
        return c.post("/v1/actuators", json={"name": "round3", "geometry": "paper"}).json()["id"]


def test_01_unauthenticated_bodies_are_refused_before_they_are_read(srv):
    pid = srv.process.pid
    idle = _rss_mib(pid)
    peak = [idle]
    done = threading.Event()

    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], _rss_mib(pid))
            time.sleep(0.02)

    answers = []

    def post():
        body = b"[" + b"1.5," * (15 * 1024 * 1024) + b"1]"  # 60 MiB of JSON floats, no token
        try:
            answers.append(httpx.post(srv.url + "/v1/actuators", content=body, timeout=60).status_code)
        except httpx.HTTPError:  # the server closed the connection before the body was sent: refused as well
            answers.append("closed")

    sampler = threading.Thread(target=sample)
    sampler.start()
    t0 = time.perf_counter()
    threads = [threading.Thread(target=post) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    done.set()
    sampler.join()
    assert set(answers) <= {401, "closed"} and 401 in answers, answers
    assert peak[0] - idle < 200, (idle, peak)  # was +1,493 MiB: every body buffered, then parsed
    assert elapsed < 10, elapsed
    r = httpx.post(srv.url + "/v1/actuators", json={"name": "x", "geometry": "paper"})
    assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")
    assert httpx.get(srv.url + "/v1/actuators", headers={"accept": "text/html"}).status_code == 303  # a browser


def test_02_a_killed_pool_heals_and_a_saturated_one_answers_503(srv, actuator):
    with srv.client() as c:
        before = set(_children(srv.process.pid))
        assert c.post(f"/v1/actuators/{actuator}/designs", json={"samples": 10}).status_code == 200
        pool = [
            pid
            for pid in set(_children(srv.process.pid)) - before
            if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
        ]
        assert pool
        for pid in pool:
            os.kill(pid, signal.SIGKILL)  # as the OOM killer would
        time.sleep(0.3)
        assert c.post(f"/v1/actuators/{actuator}/designs", json={"samples": 10}).status_code == 200  # was 500
        heavy = {"samples": 200, "candidates": 3000, "criterion": "validation"}
        answers = []

        def design():
            with srv.client() as own:
                r = own.post(f"/v1/actuators/{actuator}/designs", json=heavy, timeout=120)
                answers.append((r.status_code, r.headers.get("retry-after")))

        threads = [threading.Thread(target=design) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert {code for code, _ in answers} <= {200, 503} and (200, None) in answers, answers
        assert all(retry for code, retry in answers if code == 503)  # 503 with Retry-After, never a 500
        assert c.post(f"/v1/actuators/{actuator}/designs", json={"samples": 10}).status_code == 200


class _RecordingPool:
    """Stands in for the interactive pool: records what would run off the request thread."""

    def __init__(self):
        self.calls = []

    async def run(self, fn, *args, timeout_s=120.0):
        self.calls.append(fn.__name__)
        return fn(*args)


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused-real-token"))
    app.dependency_overrides[get_token] = lambda: TOKEN
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    pool = _RecordingPool()
    app.dependency_overrides[get_interactive] = lambda: pool
    with TestClient(app, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        c.pool = pool
        yield c


def _succeeded_tracker(client):
    from tests.app.test_routes import _succeeded
    from tests.factors.test_registration import _tracker_campaign

    tracker, *_ = _tracker_campaign(4)

    class Campaign:
        session = tracker

    return _succeeded(client, Campaign, "tracker-off-thread")


def test_03_validation_registration_and_large_kinematics_run_off_the_request_thread(client, monkeypatch):
    from factors import registration
    from tests.factors.test_registration import _tracker_campaign

    a, job_id, _ = _succeeded_tracker(client)
    day2, *_ = _tracker_campaign(5)
    sid = client.post(f"/v1/actuators/{a}/sessions", json=day2.to_dict()).json()["id"]
    solved = []
    original = registration.reregister
    monkeypatch.setattr(registration, "reregister", lambda *a, **k: solved.append(1) or original(*a, **k))
    r = client.post(f"/v1/calibrations/{job_id}/registrations", json={"session_id": sid})
    assert r.status_code == 200 and solved == [1], (r.text, solved)  # solved once (was twice)
    r = client.post(f"/v1/calibrations/{job_id}/validations", json={"session_id": sid, "reregister": True})
    assert r.status_code == 200
    legs = np.full((5000, 6), 657.5)
    r = client.post(f"/v1/calibrations/{job_id}/forward-kinematics", json={"leg_lengths": legs.tolist()})
    assert r.status_code == 200
    assert client.pool.calls == ["registration_document", "validation_document", "kinematics_document"]


def test_03_limits_are_checked_before_forward_kinematics(client):
    from app import services
    from kinematics.errors import InputError
    from kinematics.geometry import Geometry

    doc = PAPER.geometry.to_dict()
    doc["stroke_mm"] = [600.0, 720.0]
    model = Geometry.from_dict(doc)
    legs = np.full((100_000, 6), 5000.0)  # unreachable: the damped Newton would iterate on every row
    legs[0] = 657.5
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="stroke"):
        services.forward_kinematics(model, legs)
    assert time.perf_counter() - t0 < 2.0  # was 30 s: the FK ran first


def test_04_sign_out_remembers_only_cookies_it_signed_and_looks_them_up_at_once():
    from app.core import security

    token = "t" * 32
    forged = f"{'a' * 32}.{int(time.time()) + 3600}.{'0' * 64}"
    size = len(security._revoked)
    assert not security.revoke_session_cookie(forged, token) and len(security._revoked) == size
    assert not security.revoke_session_cookie(f"{int(time.time()) + 3600}.{'0' * 64}", token)  # the old shape
    for _ in range(20_000):  # a large sign-out list: lookups stay O(1)
        security._revoked[os.urandom(16).hex()] = int(time.time()) + 3600
    cookie = security.make_session_cookie(token)
    t0 = time.perf_counter()
    for _ in range(1000):
        assert security.session_cookie_valid(cookie, token)
    assert (time.perf_counter() - t0) / 1000 < 1e-3
    security._revoked.update({os.urandom(16).hex(): 1 for _ in range(10)})  # long expired
    security._next_prune[0] = 0.0
    assert security.revoke_session_cookie(cookie, token)
    assert not security.session_cookie_valid(cookie, token)
    assert all(expiry > time.time() for expiry in security._revoked.values())  # the expired ones were pruned


def test_05_each_sign_in_gets_its_own_random_session():
    from app.core import security

    token = "k" * 32
    now = time.time()
    first, second = security.make_session_cookie(token, now), security.make_session_cookie(token, now)
    assert first != second  # same second, different sessions (was the same cookie)
    security.revoke_session_cookie(first, token)
    assert not security.session_cookie_valid(first, token) and security.session_cookie_valid(second, token)
    third = security.make_session_cookie(token, now)
    assert security.session_cookie_valid(third, token)  # a sign-in after a sign-out is not the revoked cookie


def test_06_the_docs_page_runs_no_inline_script(srv):
    page = httpx.get(srv.url + "/docs")
    assert page.status_code == 200 and "default-src 'self'" in page.headers["content-security-policy"]
    assert not re.search(r"<script>(?!\s*</script>)", page.text), "an inline script: the CSP blocks it"
    scripts = re.findall(r'<script src="([^"]+)"', page.text)
    assert all(httpx.get(srv.url + src).status_code == 200 for src in scripts) and len(scripts) == 2


@pytest.mark.parametrize(
    ("geometry", "field"),
    [
        ({"home_height": 1e12}, "home_height"),
        (
            {"platform_joints": [[1e200, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1]]},
            "platform_joints",
        ),
        ({"workspace": {"position_mm": [1e9, 1, 1], "orientation_deg": [1, 1, 1]}}, "workspace.position_mm"),
    ],
)
def test_07_implausible_geometries_are_refused_quoting_the_value(client, geometry, field):
    doc = {**PAPER.geometry.to_dict(), **geometry}
    r = client.post("/v1/actuators", json={"name": f"odd-{field}", "geometry": doc})
    assert r.status_code == 422 and r.json()["field"].startswith(f"geometry.{field}"), r.text
    assert "e+" in r.json()["detail"] or "1e" in r.json()["detail"]  # the value sent is quoted


def test_07_a_pose_of_1e308_and_the_smallest_noise_are_answered_not_crashed(client):
    from factors.solver import calibrate
    from kinematics.session import MIN_SIGMA, Noise, Session

    a = client.post("/v1/actuators", json={"name": "odd-pose", "geometry": "paper"}).json()["id"]
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=30, seed=2)
    doc = c.session.to_dict()
    doc["samples"][4]["pose"] = [1e308, 0, 564, 0, 0, 0]
    r = client.post(f"/v1/actuators/{a}/sessions", json=doc)
    assert r.status_code == 422 and r.json()["field"] == "samples[4].pose", r.text  # was a 500
    doc = c.session.to_dict()
    doc["noise"] = {"position_mm": 1e-9, "orientation_deg": 1e-9}
    r = client.post(f"/v1/actuators/{a}/sessions", json=doc)
    assert r.status_code == 422 and "noise.position_mm" in r.json()["field"]
    tiny = Session.from_dict({**c.session.to_dict(), "noise": {"position_mm": MIN_SIGMA, "orientation_deg": MIN_SIGMA}})
    result = calibrate(tiny)  # data 10,000x noisier than the smallest declaration: a verdict, no crash
    assert not result.usable and result.quality.reasons
    assert Noise.from_dict(result.noise.declared.to_dict()) == tiny.noise


def test_08_lists_do_not_read_stored_bodies(client):
    from app.db.models import CalibrationJob, MeasurementSession
    from app.summary import result_summary
    from factors.solver import calibrate

    a = client.post("/v1/actuators", json={"name": "large-lists", "geometry": "paper"}).json()["id"]
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=50, seed=8)
    result = calibrate(c.session)
    big_result = result.to_dict()
    big_result["samples"] = big_result["samples"] * 2000  # 100,000 per-sample blocks
    big_session = c.session.to_dict()
    big_session["samples"] = big_session["samples"] * 2000
    with client.app.state.sessionmaker() as db:
        for _ in range(3):
            session = MeasurementSession(
                actuator_id=a,
                content_type="application/json",
                raw="x" * 10_000_000,
                document=big_session,
                n_samples=100_000,
            )
            db.add(session)
            db.flush()
            summary = result_summary(result)
            db.add(
                CalibrationJob(
                    session_id=session.id, actuator_id=a, status="succeeded", result=big_result, summary=summary
                )
            )
        db.commit()
    from sqlalchemy import event

    engine = client.app.state.engine
    loaded = []

    def record(_conn, _cursor, statement, *_args):
        loaded.append(statement)

    event.listen(engine, "after_cursor_execute", record)
    timings = {}
    for name, url in (
        ("sessions", f"/v1/actuators/{a}/sessions"),
        ("history", f"/v1/actuators/{a}/calibrations"),
        ("drift 404", f"/v1/actuators/{a}/drift?to_id=999999"),
    ):
        t0 = time.perf_counter()
        r = client.get(url)
        timings[name] = time.perf_counter() - t0
        assert r.status_code in (200, 404), r.text
    event.remove(engine, "after_cursor_execute", record)
    # the statements are the check; the time only a coarse guard, half the fastest of the old 1.0, 2.1 and 1.8 s
    # (0.1 s failed once on a loaded 2-core machine at 0.101 s with the bodies unread)
    assert all(t < 0.5 for t in timings.values()), timings
    statements = " ".join(loaded).lower()
    assert "calibrations.result" not in statements and "sessions.document" not in statements
    assert "sessions.raw" not in statements


def test_09_connections_that_never_finish_their_headers_are_closed(srv):
    socks = []
    for _ in range(300):
        s = socket.create_connection(("127.0.0.1", srv.port))
        s.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
        socks.append(s)
    t0 = time.perf_counter()
    assert httpx.get(srv.url + "/health", timeout=5).status_code == 200  # serving meanwhile
    deadline = time.monotonic() + 10
    closed = 0
    for s in socks:
        s.settimeout(max(deadline - time.monotonic(), 0.1))
        with contextlib.suppress(TimeoutError, OSError):
            closed += s.recv(1) == b""
        s.close()
    assert closed == 300, closed  # the header deadline (2 s here) closed every one (they stayed open)
    assert time.perf_counter() - t0 < 12


@pytest.mark.parametrize(
    ("request_kwargs", "field"),
    [
        ({"json": {"name": "   ", "geometry": "paper"}}, "name"),
        ({"json": {"name": "QTT\u202e rotcelfer", "geometry": "paper"}}, "name"),
    ],
)
def test_10_blank_and_bidirectional_names_are_refused(client, request_kwargs, field):
    r = client.post("/v1/actuators", **request_kwargs)
    assert r.status_code == 422 and r.json()["field"] == field, r.text


def test_10_json_without_content_type_csv_parameters_on_json_and_huge_angles(client):
    import json

    r = client.post("/v1/actuators", content=json.dumps({"name": "no-type", "geometry": "paper"}))
    assert r.status_code == 201, r.text  # was a 422 naming no field
    a = r.json()["id"]
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=30, seed=3)
    r = client.post(f"/v1/actuators/{a}/sessions", json=c.session.to_dict(), params={"position_mm": 0.01})
    assert r.status_code == 422 and r.json()["field"] == "position_mm" and "text/csv" in r.json()["detail"]
    from tests.app.test_routes import _succeeded

    _, job_id, _ = _succeeded(client, c, "huge-angles")
    body = {"poses": [[0, 0, 564.124, 1e300, 0, 0]], "allow_outside_limits": True}
    r = client.post(f"/v1/calibrations/{job_id}/inverse-kinematics", json=body)
    assert r.status_code == 422 and r.json()["field"] == "poses[0]" and "does not apply" in r.json()["detail"]
