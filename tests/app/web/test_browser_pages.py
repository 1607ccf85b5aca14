"""The browser pages in headless Chromium (Debian's chromium + chromium-driver, via Selenium).

Login page -> token -> HttpOnly SameSite=Strict cookie -> index -> actuator ->
report, at a desktop and a phone width. The screenshots shown in the README (docs/*.png) are written
there only when asked (``SUBCAL_SCREENSHOTS=docs``), else beside the test's temporary files, so that a test
run never rewrites tracked files. CI installs Chromium; elsewhere the test is skipped when it is missing.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from benchmarks.local_server import TOKEN, Server, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.parameters import ParameterLayout
from kinematics.simulate import noise_for_level, simulate_campaign

ROOT = Path(__file__).resolve().parents[3]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")

if not (CHROMIUM and DRIVER) and os.environ.get("CI") != "true":
    pytest.skip("Debian chromium and chromium-driver are not installed", allow_module_level=True)


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--window-size=1200,1600",
    ):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    paper = PRESETS["paper"]
    with Server(tmp_path_factory.mktemp("browser")) as srv, srv.client() as client:  # stopped whatever fails
        actuator = client.post("/v1/actuators", json={"name": "QTT subreflector", "geometry": "paper"}).json()["id"]
        truth = np.random.default_rng(3).uniform(-1, 1, ParameterLayout().n_params)  # one actuator, two campaigns
        for seed in (3, 4):  # two calibrations: the actuator page draws a trend, the report a drift verdict
            c = simulate_campaign(
                paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=50, seed=seed, true_parameters=truth
            )
            sid = client.post(f"/v1/actuators/{actuator}/sessions", json=c.session.to_dict()).json()["id"]
            wait_for_job(client, client.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
        _campaign(client, actuator)
        yield srv


def _campaign(client, actuator: int) -> None:
    """A live campaign with two answers: the actuator page draws its chart."""
    from kinematics.inverse import leg_lengths
    from kinematics.rotations import poses_deg_to_rad

    noise = noise_for_level("mid")
    body = {"noise": noise.to_dict(), "target_position_mm": 0.01, "max_poses": 60}
    campaign = client.post(f"/v1/actuators/{actuator}/campaigns", json=body).json()
    rng = np.random.default_rng(7)
    for _ in range(2):
        poses = np.array(campaign["answer"]["next_poses"], float)
        legs = leg_lengths(PRESETS["paper"].geometry, poses_deg_to_rad(poses))
        read = poses + rng.standard_normal(poses.shape) * np.r_[[noise.position_mm] * 3, [noise.orientation_deg] * 3]
        samples = [{"leg_lengths": l.tolist(), "pose": p.tolist()} for l, p in zip(legs, read, strict=True)]
        campaign = client.post(f"/v1/campaigns/{campaign['id']}/measurements", json={"samples": samples}).json()


# Every text of every chart shown: its rendered size (the font size times the chart's scale) and whether it lies
# inside its chart. A 760-wide chart shrunk to a phone drew 10 px text at about 5 px.
CHART_TEXT = """
const out = [];
for (const svg of document.querySelectorAll('svg')) {
  const box = svg.getBoundingClientRect();
  if (box.width === 0) continue;  // not shown at this width
  const scale = box.width / svg.viewBox.baseVal.width;
  for (const t of svg.querySelectorAll('text')) {
    const r = t.getBoundingClientRect();
    out.push({chart: svg.getAttribute('class'), text: t.textContent.slice(0, 40),
              px: parseFloat(t.getAttribute('font-size')) * scale,
              inside: r.left >= box.left - 1 && r.right <= box.right + 1});
  }
}
return out;
"""


def _charts_readable(browser, min_px: float) -> list[dict]:
    texts = browser.execute_script(CHART_TEXT)
    assert texts, "no chart shown"
    small = [t for t in texts if t["px"] < min_px]
    cut = [t for t in texts if not t["inside"]]
    assert not small and not cut, str({"too small": small[:5], "cut off": cut[:5]})
    return texts


def _wait(browser, condition):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(browser, 20).until(condition)


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    """Where screenshots go: ``SUBCAL_SCREENSHOTS`` (relative to the repository, e.g. ``docs``), else a temp dir."""
    asked = os.environ.get("SUBCAL_SCREENSHOTS")
    folder = (ROOT / asked) if asked else tmp_path_factory.mktemp("screenshots")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def test_login_index_report(browser, server, shots):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec

    browser.get(server.url + "/ui")
    _wait(browser, ec.url_contains("/login"))  # not signed in yet
    browser.find_element(By.ID, "token").send_keys("wrong")
    browser.find_element(By.ID, "submit").click()
    _wait(browser, ec.url_contains("error=1"))
    assert "Wrong token" in browser.page_source
    browser.find_element(By.ID, "token").send_keys(TOKEN)
    browser.find_element(By.ID, "submit").click()
    _wait(browser, ec.url_matches(r"/ui$"))
    cookie = browser.get_cookie("subcal_session")
    assert cookie["httpOnly"] is True and cookie["sameSite"] == "Strict"
    assert TOKEN not in cookie["value"]
    browser.find_element(By.LINK_TEXT, "QTT subreflector").click()
    _wait(browser, ec.presence_of_element_located((By.LINK_TEXT, "report")))
    assert "succeeded" in browser.page_source
    trend = browser.find_element(By.ID, "trend")  # accuracy per calibration (dots), drift per campaign (squares)
    # two calibrations in the predicted-accuracy and fit panels each, one drift mark in the drift panel, dates on x
    assert len(trend.find_elements(By.TAG_NAME, "circle")) == 5 and trend.size["width"] > 300
    assert len([t for t in trend.find_elements(By.TAG_NAME, "text") if re.search(r"\d\d-\d\d", t.text)]) >= 2
    assert "no change, command moves" in browser.page_source  # the history table's drift column: same actuator
    sessions = browser.find_element(By.ID, "sessions").text
    assert "base" in sessions and "simulated" in sessions and "50" in sessions  # frame, name, samples
    browser.set_window_size(1280, 1400)
    texts = _charts_readable(browser, 9.5)  # the desktop: the wide charts, titles whole and inside
    assert {t["chart"] for t in texts} == {"wide", "campaign wide"}
    browser.save_screenshot(str(shots / "ui-actuator.png"))
    page = browser.current_url
    browser.set_window_size(390, 844)  # a phone: the page fits its width, the tables scroll inside it
    browser.get(page)
    _wait(browser, ec.presence_of_element_located((By.ID, "trend")))
    width = browser.execute_script("return window.innerWidth")
    assert browser.execute_script("return document.documentElement.scrollWidth") <= width + 1
    assert browser.find_element(By.ID, "trend").size["width"] <= width
    texts = _charts_readable(browser, 9.0)  # the phone: the narrow charts, text at about its drawn size
    assert {t["chart"] for t in texts} == {"narrow", "campaign narrow"}
    browser.save_screenshot(str(shots / "ui-actuator-phone.png"))
    browser.set_window_size(1200, 1600)
    browser.find_elements(By.LINK_TEXT, "report")[0].click()  # newest first: it has a previous calibration
    _wait(browser, ec.text_to_be_present_in_element((By.TAG_NAME, "h1"), "Calibration report"))
    verdict = browser.find_element(By.ID, "verdict")
    assert verdict.text.startswith("Usable.") and verdict.location["y"] < 300  # the answer comes first
    assert browser.find_element(By.ID, "accuracy").is_displayed()
    assert "Drift since the previous calibration" in browser.page_source
    images = browser.find_elements(By.TAG_NAME, "img")
    assert len(images) >= 4
    # every inline figure decoded and laid out by the browser
    assert all(browser.execute_script("return arguments[0].naturalWidth", img) > 100 for img in images)
    browser.save_screenshot(str(shots / "report.png"))
    browser.set_window_size(390, 844)  # the report on a phone: it fits the width (viewport meta; wide tables scroll)
    browser.get(browser.current_url)
    _wait(browser, ec.presence_of_element_located((By.ID, "verdict")))
    width = browser.execute_script("return window.innerWidth")
    assert browser.execute_script("return document.documentElement.scrollWidth") <= width + 1
    browser.set_window_size(1200, 1600)


def test_sign_out_revokes_the_session(browser, server):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec

    browser.get(server.url + "/ui")
    if "/login" in browser.current_url:
        browser.find_element(By.ID, "token").send_keys(TOKEN)
        browser.find_element(By.ID, "submit").click()
        _wait(browser, ec.url_matches(r"/ui$"))
    stolen = browser.get_cookie("subcal_session")["value"]
    browser.find_element(By.ID, "logout").click()
    _wait(browser, ec.url_contains("/login"))
    browser.add_cookie({"name": "subcal_session", "value": stolen, "path": "/"})  # a copied cookie after sign-out
    browser.get(server.url + "/ui")
    _wait(browser, ec.url_contains("/login"))


def test_report_needs_a_session(browser, server):
    from selenium.webdriver.support import expected_conditions as ec

    browser.delete_all_cookies()
    browser.get(server.url + "/v1/calibrations/1/report")
    _wait(browser, ec.url_contains("/login"))  # a browser without a session is sent to sign in
    assert "API token" in browser.page_source


def test_the_api_documentation_lists_the_operations_with_no_network(browser, server):
    """/docs: Swagger UI's start-up is a file (the CSP forbids inline scripts); its assets come from the package."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    browser.get_log("browser")  # what the earlier pages logged
    browser.get(server.url + "/docs")
    WebDriverWait(browser, 20).until(ec.presence_of_element_located((By.CSS_SELECTOR, ".opblock")))
    operations = browser.find_elements(By.CSS_SELECTOR, ".opblock-summary-path")
    paths = {op.text.replace("\u200b", "") for op in operations}
    assert "/v1/actuators" in paths and len(operations) > 20, paths
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors  # no CSP violation, no request that left the machine
