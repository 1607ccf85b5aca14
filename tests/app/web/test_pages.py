"""The operator pages and /docs (on a live server, and in-process): a result without a variance factor renders,
ids out of range are 404, /docs is offline and runs no inline script, a browser without a session goes to the
login page."""

from __future__ import annotations

import re

import httpx

from benchmarks.local_server import TOKEN
from kinematics.geometry import PRESETS
from kinematics.session import Session
from tests.app.live import login, paper_session_doc

PAPER = PRESETS["paper"]


def test_a_result_without_variance_factor_renders_in_the_ui(client):
    """A stored result with no variance factor (an older version calibrated sessions without redundancy, which
    are refused at upload now) still renders: shown as "-"."""
    from app.db.models import CalibrationJob, utcnow
    from tests.app.api.test_routes import _succeeded

    class Campaign:
        session = Session.from_dict(paper_session_doc(20, seed=3))

    actuator, job_id, _ = _succeeded(client, Campaign, "no-variance-factor")
    with client.app.state.sessionmaker() as db:
        job = db.get(CalibrationJob, job_id)
        job.result = {**job.result, "variance_factor": None}
        job.summary, job.finished_at = None, utcnow()
        db.commit()
    assert client.post("/login", data={"token": TOKEN}, follow_redirects=False).status_code in (200, 303)
    r = client.get(f"/ui/actuators/{actuator}", headers={"Authorization": ""})
    assert r.status_code == 200 and "variance factor -" in r.text


def test_out_of_range_ui_ids_are_404(live):
    with httpx.Client(base_url=live.url, cookies={"subcal_session": login(live)}) as c:
        for ident in ("9223372036854775808", "-1", "0"):
            assert c.get(f"/ui/actuators/{ident}").status_code == 404


def test_offline_docs_root_redirect_and_browser_redirect(live):
    with httpx.Client(base_url=live.url, follow_redirects=False) as c:
        docs = c.get("/docs").text
        assert "cdn" not in docs.lower() and "/static/swagger/swagger-ui-bundle.js" in docs
        assert c.get("/static/swagger/swagger-ui-bundle.js").status_code == 200
        assert c.get("/").headers["location"] == "/ui"
        r = c.get("/v1/actuators", headers={"accept": "text/html,application/xhtml+xml"})
        assert r.status_code == 303 and r.headers["location"] == "/login"


def test_the_docs_page_runs_no_inline_script(live):
    page = httpx.get(live.url + "/docs")
    assert page.status_code == 200 and "default-src 'self'" in page.headers["content-security-policy"]
    assert not re.search(r"<script>(?!\s*</script>)", page.text), "an inline script: the CSP blocks it"
    scripts = re.findall(r'<script src="([^"]+)"', page.text)
    assert all(httpx.get(live.url + src).status_code == 200 for src in scripts) and len(scripts) == 2


def test_the_index_shows_each_actuators_latest_date_accuracy_requirement_and_drift(client):
    from datetime import UTC, datetime

    from app.db.models import CalibrationJob

    a = client.post("/v1/actuators", json={"name": "indexed", "geometry": "paper", "required_accuracy_mm": 0.005})
    session = client.post(f"/v1/actuators/{a.json()['id']}/sessions", json=paper_session_doc(seed=71)).json()["id"]
    job = client.post(f"/v1/sessions/{session}/calibrations").json()["id"]
    with client.app.state.sessionmaker() as db:  # as a worker would store it
        row = db.get(CalibrationJob, job)
        row.status, row.finished_at = "succeeded", datetime(2026, 12, 20, 8, 30, tzinfo=UTC)
        row.result = {}
        row.summary = {
            "predicted_position_mm": 0.0081, "required_position_mm": 0.005, "meets_requirement": False,
            "drift": {"position_mm": 0.012, "changed": True},
        }  # fmt: skip
        db.commit()
    assert client.post("/login", data={"token": TOKEN}, follow_redirects=False).status_code in (200, 303)
    page = client.get("/ui", headers={"Authorization": ""}).text
    row = page[page.index("indexed") :].split("</tr>")[0]
    assert "2026-12-20 08:30" in row and "0.0081" in row and "DOES NOT MEET 0.005 mm" in row
    assert "changed, command moves 0.012 mm" in row
