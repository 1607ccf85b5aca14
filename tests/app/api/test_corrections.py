"""Records an operator can correct, with history kept (app/api/routes: PATCH actuators, DELETE sessions, cancel
calibrations; app.db.crud): a change keeps its value before, a used session is marked removed (not erased), a
cancelled job says so and its worker's late result is discarded; ``subcal history`` reads it all from a server.
None of these existed on the main of 2026-12-18 (405 for PATCH and DELETE)."""

from __future__ import annotations

import subprocess
import sys

from app.db.models import CalibrationJob
from app.jobs import queue
from benchmarks.local_server import TOKEN
from tests.app.live import paper_session_doc, upload


def _actuator(c, name: str = "patchable", **fields) -> int:
    r = c.post("/v1/actuators", json={"name": name, "geometry": "paper", **fields})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_an_actuators_fields_are_corrected_and_each_change_is_kept(client):
    a = _actuator(client, required_accuracy_mm=0.005)
    r = client.patch(f"/v1/actuators/{a}", json={"required_accuracy_mm": 0.01, "priors": {"base_joints_mm": 0.5}})
    assert r.status_code == 200, r.text
    assert r.json()["required_accuracy_mm"] == 0.01 and r.json()["priors"] == {"base_joints_mm": 0.5}
    assert (
        client.patch(f"/v1/actuators/{a}", json={"required_accuracy_mm": None}).json()["required_accuracy_mm"] is None
    )
    assert client.patch(f"/v1/actuators/{a}", json={"name": " renamed "}).json()["name"] == "renamed"
    assert client.get(f"/v1/actuators/{a}").json()["name"] == "renamed"
    changes = client.get(f"/v1/actuators/{a}/changes").json()
    assert [c["kind"] for c in changes] == ["actuator updated"] * 3
    assert changes[0]["detail"] == {"name": ["patchable", "renamed"]}
    assert changes[1]["detail"] == {"required_accuracy_mm": [0.01, None]}
    assert changes[2]["detail"]["required_accuracy_mm"] == [0.005, 0.01]
    assert changes[2]["detail"]["priors"] == [None, {"base_joints_mm": 0.5}]
    _actuator(client, "taken")
    r = client.patch(f"/v1/actuators/{a}", json={"name": "taken"})
    assert r.status_code == 409 and "'taken' exists already" in r.json()["detail"]
    for body, field in (
        ({"geometry": "paper"}, "geometry"),
        ({"name": None}, "name"),
        ({"priors": {"x": 1}}, "priors"),
    ):
        r = client.patch(f"/v1/actuators/{a}", json=body)
        assert r.status_code == 422 and r.json()["field"].startswith(field), r.text
    assert "a changed actuator is a new actuator" in client.patch(f"/v1/actuators/{a}", json={"geometry": 1}).text
    assert len(client.get(f"/v1/actuators/{a}/changes").json()) == 3  # refused changes log nothing


def test_an_unused_session_is_erased_and_a_used_one_marked_removed(client):
    a = _actuator(client)
    unused = upload(client, a, paper_session_doc(seed=51)).json()["id"]
    r = client.delete(f"/v1/sessions/{unused}", params={"reason": "wrong tracker file"})
    assert r.status_code == 200 and r.json() == {"id": unused, "erased": True, "used_by_calibrations": []}
    assert client.get(f"/v1/sessions/{unused}").status_code == 404
    doc = paper_session_doc(seed=52)
    used = upload(client, a, doc).json()["id"]
    job = client.post(f"/v1/sessions/{used}/calibrations").json()["id"]
    r = client.delete(f"/v1/sessions/{used}", params={"reason": "tracker not warmed up"})
    assert r.status_code == 200 and r.json() == {"id": used, "erased": False, "used_by_calibrations": [job]}
    kept = client.get(f"/v1/sessions/{used}").json()
    assert kept["removed_at"] is not None and kept["removed_reason"] == "tracker not warmed up"
    assert used not in [s["id"] for s in client.get(f"/v1/actuators/{a}/sessions").json()]
    assert client.get(f"/v1/calibrations/{job}").status_code == 200  # its calibration stays
    r = client.post(f"/v1/sessions/{used}/calibrations")
    assert r.status_code == 409 and "was removed (tracker not warmed up)" in r.json()["detail"]
    r = client.post(f"/v1/actuators/{a}/calibrations", json={"sessions": [used]})
    assert r.status_code == 409 and "sessions[0]" in r.json()["detail"]
    assert client.delete(f"/v1/sessions/{used}", params={"reason": "again"}).status_code == 409
    assert upload(client, a, doc).status_code == 201  # the removed samples may be measured in again
    assert client.delete(f"/v1/sessions/{used}").status_code == 422  # a removal says why
    kinds = [(c["kind"], c["target"], c["detail"]["reason"]) for c in client.get(f"/v1/actuators/{a}/changes").json()]
    assert kinds == [
        ("session removed", f"session {used}", "tracker not warmed up"),
        ("session removed", f"session {unused}", "wrong tracker file"),
    ]


def test_a_queued_calibration_is_cancelled_and_says_so(client):
    a = _actuator(client)
    session = upload(client, a, paper_session_doc(seed=53)).json()["id"]
    job = client.post(f"/v1/sessions/{session}/calibrations").json()["id"]
    r = client.post(f"/v1/calibrations/{job}/cancel", params={"reason": "wrong options"})
    assert r.status_code == 200, r.text
    assert (
        r.json()["status"] == "cancelled" and r.json()["error"]["detail"] == "cancelled by an operator: wrong options"
    )
    assert client.get(f"/v1/actuators/{a}/calibrations").json()[0]["status"] == "cancelled"
    again = client.post(f"/v1/calibrations/{job}/cancel", params={"reason": "twice"})
    assert again.status_code == 409 and "is cancelled already" in again.json()["detail"]
    model = client.get(f"/v1/calibrations/{job}/model")
    assert model.status_code == 409 and "was cancelled by an operator: wrong options" in model.json()["detail"]
    with client.app.state.sessionmaker() as db:  # nothing left to claim
        assert queue.claim_next(client.app.state.sessionmaker, "w") is None
        assert db.get(CalibrationJob, job).status == "cancelled"


def test_a_running_calibration_cancelled_discards_its_workers_late_result(client):
    a = _actuator(client)
    session = upload(client, a, paper_session_doc(seed=54)).json()["id"]
    job = client.post(f"/v1/sessions/{session}/calibrations").json()["id"]
    factory = client.app.state.sessionmaker
    claimed = queue.claim_next(factory, "worker-1")
    assert claimed is not None and claimed.id == job
    assert client.post(f"/v1/calibrations/{job}/cancel", params={"reason": "taking too long"}).status_code == 200
    assert queue.finish(factory, job, "worker-1", result={"late": True}) is False  # the worker lost it
    read = client.get(f"/v1/calibrations/{job}").json()
    assert read["status"] == "cancelled" and read.get("result") is None


def test_subcal_history_prints_an_actuators_calibrations_and_corrections(live, tmp_path):
    with live.client() as c:
        a = _actuator(c, "history-cli", required_accuracy_mm=0.05)
        session = upload(c, a, paper_session_doc(seed=55)).json()["id"]
        job = c.post(f"/v1/sessions/{session}/calibrations").json()["id"]
        c.patch(f"/v1/actuators/{a}", json={"required_accuracy_mm": 0.04})
    env = {"PATH": "/usr/bin:/bin", "SUBCAL_API_TOKEN": TOKEN}
    cmd = [sys.executable, "-m", "app", "history", "--server", live.url, "history-cli"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"actuator {a} 'history-cli'; required accuracy 0.04 mm" in p.stdout
    assert f"{job:>5}  " in p.stdout and str(session) in p.stdout
    assert "actuator updated" in p.stdout and "required_accuracy_mm: 0.05 -> 0.04" in p.stdout
    p = subprocess.run([*cmd, "--token", "wrong-token-0123456789"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "401" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run(
        [sys.executable, "-m", "app", "history", "--server", "http://127.0.0.1:9", str(a), "--token", TOKEN],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 2 and "cannot reach http://127.0.0.1:9" in p.stderr and "Traceback" not in p.stderr
