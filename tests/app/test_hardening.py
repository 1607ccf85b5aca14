"""Every finding of the second hardening review, replayed against a live server (one test per item)."""

from __future__ import annotations

import json
import os
import signal
import stat
import threading
import time

import httpx
import pytest

from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign
from tests.local_server import TOKEN, Server, _children, wait_for_job

PAPER = PRESETS["paper"]
MAX_BODY = 400_000


def _doc(n=50, seed=1):
    return simulate_campaign(
        PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=n, seed=seed
    ).session.to_dict()


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    server = Server(
        tmp_path_factory.mktemp("hardening"), SUBCAL_WORKERS="1", SUBCAL_MAX_BODY_BYTES=str(MAX_BODY)
    ).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def actuator(srv):
    with srv.client() as c:
        return c.post("/v1/actuators", json={"name": "hardening", "geometry": "paper"}).json()["id"]


def _upload(c, actuator, body, **kw):
    return c.post(f"/v1/actuators/{actuator}/sessions", **(kw or {"json": body}))


def test_01_bad_cookies_are_401_or_a_login_redirect(srv):
    for cookie in ("\xb2.abc", "9" * 5000 + ".ab", "1." + "a" * 64):
        header = [(b"cookie", f"subcal_session={cookie}".encode("latin-1"))]  # raw bytes, as a client may send
        with httpx.Client(base_url=srv.url, headers=header) as c:
            assert c.get("/ui").status_code == 303
            assert c.get("/v1/actuators").status_code == 401


def test_02_a_result_without_variance_factor_renders_in_the_ui(srv, actuator):
    with srv.client() as c:
        sid = _upload(c, actuator, _doc(7, seed=3)).json()["id"]  # 42 equations for 42 parameters: no redundancy
        job = wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
        assert job["result"]["variance_factor"] is None
        cookie = _login(srv)
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": cookie}) as c:
        r = c.get(f"/ui/actuators/{actuator}")
        assert r.status_code == 200 and "variance factor -" in r.text


def _login(srv) -> str:
    with httpx.Client(base_url=srv.url) as c:
        r = c.post("/login", data={"token": TOKEN})
        return r.cookies["subcal_session"]


def test_03_deep_json_huge_integers_and_cr_only_csv(srv, actuator):
    with srv.client() as c:
        for depth in (5_000, 100_000):
            for body in ("[" * depth + "]" * depth, '{"a":' * depth + "1" + "}" * depth):
                r = c.post(
                    f"/v1/actuators/{actuator}/sessions", content=body, headers={"content-type": "application/json"}
                )
                assert r.status_code in (413, 422), r.status_code
        doc = _doc()
        for field in ("pose", "leg_lengths"):
            bad = json.loads(json.dumps(doc))
            text = json.dumps(bad).replace(str(bad["samples"][2][field][0]), "1" * 400, 1)
            r = c.post(f"/v1/actuators/{actuator}/sessions", content=text, headers={"content-type": "application/json"})
            assert r.status_code == 422 and "samples[2]" in r.json()["field"], r.text
        r = c.post(
            "/v1/actuators",
            content='{"name": "big", "geometry": {"platform_joints": [[' + "1" * 400 + ",0,0]]}}",
            headers={"content-type": "application/json"},
        )
        assert r.status_code == 422
        rows = ["l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw"] + [
            ",".join(map(repr, s["leg_lengths"] + s["pose"])) for s in doc["samples"]
        ]
        r = c.post(
            f"/v1/actuators/{actuator}/sessions",
            params={"position_mm": 0.0167, "orientation_deg": 0.00167},
            content="\r".join(rows),
            headers={"content-type": "text/csv; charset=utf-8"},
        )
        assert r.status_code == 201, r.text


def test_04_deep_metadata_is_refused_at_upload(srv, actuator):
    for depth in (900, 20):  # beyond the JSON parser's nesting limit, and beyond the metadata's 8 levels
        doc = _doc()
        nested: dict = {}
        for _ in range(depth):
            nested = {"a": nested}
        doc["metadata"] = nested
        with srv.client() as c:
            r = _upload(c, actuator, doc)
            assert r.status_code == 422, r.text
            assert depth == 900 or r.json()["field"].startswith("metadata"), r.text


def test_05_chunked_bodies_over_the_limit_are_413_everywhere(srv, actuator):
    def chunks():
        for _ in range(MAX_BODY // 10_000 + 5):
            yield b" " * 10_000

    with srv.client() as c:
        for path in (f"/v1/actuators/{actuator}/sessions", "/v1/actuators", "/v1/sessions/1/calibrations"):
            r = c.post(path, content=chunks(), headers={"content-type": "application/json"})
            assert r.status_code == 413, (path, r.status_code, r.text)
        assert c.get("/health").status_code == 200


def test_06_out_of_range_ui_ids_are_404(srv):
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": _login(srv)}) as c:
        for ident in ("9223372036854775808", "-1", "0"):
            assert c.get(f"/ui/actuators/{ident}").status_code == 404


def test_07_infinite_legs_after_unit_conversion_are_refused(srv, actuator):
    doc = _doc()
    doc["legs"] = {"unit": "count", "scale_mm_per_unit": [1e308] * 6}
    with srv.client() as c:
        r = _upload(c, actuator, doc)
        assert r.status_code == 422 and "leg_lengths" in r.json()["field"] and "finite" in r.json()["detail"]


def test_08_the_queue_limit_holds_under_concurrent_submissions(tmp_path):
    server = Server(tmp_path, SUBCAL_RUN_WORKERS="false", SUBCAL_QUEUE_LIMIT="3").start()
    try:
        with server.client() as c:
            a = c.post("/v1/actuators", json={"name": "queue", "geometry": "paper"}).json()["id"]
            sid = _upload(c, a, _doc()).json()["id"]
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


def test_09_solver_processes_exit_when_the_server_is_killed(tmp_path):
    server = Server(tmp_path, SUBCAL_WORKERS="2").start()
    children = _children(server.process.pid)
    assert len(children) >= 2
    server.process.send_signal(signal.SIGKILL)
    server.process.wait()
    server.process = None
    deadline = time.monotonic() + 15
    alive = children
    while time.monotonic() < deadline and alive:
        alive = [p for p in children if _alive(p)]
        time.sleep(0.2)
    assert alive == [], "solver processes outlived the server"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_10_an_innocent_job_keeps_its_attempts_and_recovery_respects_the_limit(tmp_path):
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


def test_11_unknown_methods_share_one_metrics_label(srv):
    with httpx.Client(base_url=srv.url) as c:
        for method in ("FOO", "BAR", "BAZ"):
            c.request(method, "/v1/actuators")
        text = c.get("/metrics").text
    assert 'method="FOO"' not in text and 'method="other"' in text


def test_12_private_files_security_headers_and_logout(srv, tmp_path):
    data = srv.data_dir
    assert stat.S_IMODE(os.stat(data).st_mode) == 0o700
    assert stat.S_IMODE(os.stat(data / "subcal.db").st_mode) & 0o077 == 0
    from app.core.security import load_or_create_token

    (tmp_path / "api_token").write_text("x" * 40)
    os.chmod(tmp_path / "api_token", 0o644)
    load_or_create_token(tmp_path, None)
    assert stat.S_IMODE(os.stat(tmp_path / "api_token").st_mode) == 0o600
    cookie = _login(srv)
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": cookie}) as c:
        page = c.get("/ui")
        assert page.status_code == 200
        for header in ("content-security-policy", "x-frame-options", "x-content-type-options"):
            assert header in page.headers
        c.post("/logout")
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": cookie}) as c:  # the old cookie is dead
        assert c.get("/ui").status_code == 303


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d["samples"].__setitem__(slice(None), d["samples"][:5]), "samples"),
        (
            lambda d: [s["pose"].__setitem__(slice(0, 3), [v / 1000 for v in s["pose"][:3]]) for s in d["samples"]],
            "samples",
        ),
        (lambda d: d.__setitem__("noise", {"position_mm": 1e-300, "orientation_deg": 0.001}), "noise.position_mm"),
        (lambda d: d.__setitem__("noise", {"position_mm": 1e300, "orientation_deg": 0.001}), "noise.position_mm"),
        (lambda d: d.__setitem__("geometry", {**PAPER.geometry.to_dict(), "stroke_mm": [650, 660]}), "geometry"),
        (
            lambda d: d.__setitem__(
                "geometry", {**PAPER.geometry.to_dict(), "base_joints": [PAPER.geometry.base_joints[0].tolist()] * 6}
            ),
            "geometry.base_joints",
        ),
    ],
)
def test_13_sessions_that_cannot_calibrate_are_refused_at_upload(srv, actuator, change, field):
    doc = _doc()
    change(doc)
    with srv.client() as c:
        before = len(c.get(f"/v1/actuators/{actuator}/sessions").json())
        r = _upload(c, actuator, doc)
        assert r.status_code == 422 and r.json()["field"].startswith(field), r.text
        assert len(c.get(f"/v1/actuators/{actuator}/sessions").json()) == before  # nothing stored


def test_13_legs_outside_the_actuators_stroke_are_refused_at_upload(srv):
    with srv.client() as c:
        geometry = {**PAPER.geometry.to_dict(), "stroke_mm": [600, 700]}
        a = c.post("/v1/actuators", json={"name": "short stroke", "geometry": geometry}).json()["id"]
        doc = _doc()
        del doc["geometry"]  # the actuator's
        r = _upload(c, a, doc)
        assert r.status_code == 422 and "outside its declared stroke [600, 700]" in r.json()["detail"], r.text
        assert r.json()["field"].startswith("samples[")


def test_14_csv_and_query_strictness_and_field_paths(srv, actuator):
    doc = _doc()
    rows = [";".join(f"{v}".replace(".", ",") for v in s["leg_lengths"] + s["pose"]) for s in doc["samples"]]
    csv_body = "\ufeffL1;L2;L3;L4;L5;L6;X;Y;Z;Roll;Pitch;Yaw\n" + "\n".join(rows)
    params = {"position_mm": 0.0167, "orientation_deg": 0.00167}
    with srv.client() as c:
        r = c.post(
            f"/v1/actuators/{actuator}/sessions",
            params=params,
            content=csv_body.encode(),
            headers={"content-type": "text/csv; charset=utf-8"},
        )
        assert r.status_code == 201, r.text
        dup = "l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw,x\n" + "1,2,3,4,5,6,7,8,9,10,11,12,13"
        r = c.post(
            f"/v1/actuators/{actuator}/sessions", params=params, content=dup, headers={"content-type": "text/csv"}
        )
        assert r.status_code == 422 and "twice" in r.json()["detail"]
        typo = "l1,l2,l3,l4,l5,l6,x,y,z,rol,pitch,yaw\n1,2,3,4,5,6,7,8,9,10,11,12"
        r = c.post(
            f"/v1/actuators/{actuator}/sessions", params=params, content=typo, headers={"content-type": "text/csv"}
        )
        assert r.status_code == 422 and "did you mean 'roll'" in r.json()["detail"]
        assert c.get("/v1/actuators", params={"limt": 5}).status_code == 422
        assert c.get(f"/v1/actuators/{actuator}", params={"verbose": 1}).json()["field"] == "verbose"
        bad = {"name": "paths", "geometry": {**PAPER.geometry.to_dict(), "platform_joints": [["a", 0, 0]] * 6}}
        assert c.post("/v1/actuators", json=bad).json()["field"] == "geometry.platform_joints[0][0]"
        r = c.post(f"/v1/actuators/{actuator}/designs", json={"samples": 20, "scale": 1e-300})
        assert r.status_code == 422 and r.json()["field"] == "scale"


def test_16_offline_docs_root_redirect_and_browser_redirect(srv):
    with httpx.Client(base_url=srv.url, follow_redirects=False) as c:
        docs = c.get("/docs").text
        assert "cdn" not in docs.lower() and "/static/swagger/swagger-ui-bundle.js" in docs
        assert c.get("/static/swagger/swagger-ui-bundle.js").status_code == 200
        assert c.get("/").headers["location"] == "/ui"
        r = c.get("/v1/actuators", headers={"accept": "text/html,application/xhtml+xml"})
        assert r.status_code == 303 and r.headers["location"] == "/login"


def test_server_logs_its_url(srv):
    srv.log.flush()
    assert f"listening on http://127.0.0.1:{srv.port}" in (srv.data_dir / f"server-{srv.port}.log").read_text()


def test_no_request_left_a_traceback(srv):
    srv.log.flush()
    text = (srv.data_dir / f"server-{srv.port}.log").read_text()
    assert "Traceback" not in text and '"unhandled error"' not in text
