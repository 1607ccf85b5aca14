"""The operator pages and /docs on a live server: a result without a variance factor renders, ids out of range
are 404, /docs is offline and runs no inline script, a browser without a session goes to the login page."""

from __future__ import annotations

import re

import httpx

from benchmarks.local_server import wait_for_job
from kinematics.geometry import PRESETS
from tests.app.live import login, paper_session_doc, upload

PAPER = PRESETS["paper"]


def test_a_result_without_variance_factor_renders_in_the_ui(live, live_actuator):
    with live.client() as c:
        sid = upload(c, live_actuator, paper_session_doc(7, seed=3)).json()[
            "id"
        ]  # 42 equations for 42 parameters: no redundancy
        job = wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
        assert job["result"]["variance_factor"] is None
        cookie = login(live)
    with httpx.Client(base_url=live.url, cookies={"subcal_session": cookie}) as c:
        r = c.get(f"/ui/actuators/{live_actuator}")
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
