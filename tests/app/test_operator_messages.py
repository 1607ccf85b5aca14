"""Operator experience: one validator and one set of messages for the CLI and HTTP, and the small things a new user
meets first (the token's whereabouts, the favicon, a 409 that says what to change)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from fastapi.testclient import TestClient

from app.api.deps import get_token, wake_dispatcher
from app.core.config import Settings
from app.main import create_app
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

TOKEN = "operator-token"
PAPER = PRESETS["paper"]


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused"))
    app.dependency_overrides[get_token] = lambda: TOKEN
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    with TestClient(app, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        yield c


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "app", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def _session_doc():
    return simulate_campaign(
        PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=30, seed=5
    ).session.to_dict()


def _typo(doc):
    doc["samples"][3]["leg_length"] = doc["samples"][3].pop("leg_lengths")
    return doc


def _kelvin(doc):
    doc["conditions"] = {"elevation_deg": 45.0, "temperature_c": 288.0}
    return doc


@pytest.mark.parametrize("spoil", [_typo, _kelvin], ids=["leg_length typo", "temperature in kelvin"])
def test_the_cli_and_http_say_the_same_about_the_same_session(client, tmp_path, spoil):
    doc = spoil(_session_doc())
    (tmp_path / "s.json").write_text(json.dumps(doc))
    cli = _cli("calibrate", "s.json", "-o", "r.json", cwd=tmp_path)
    a = client.post("/v1/actuators", json={"name": "messages", "geometry": "paper"}).json()["id"]
    http = client.post(f"/v1/actuators/{a}/sessions", json=doc).json()
    assert cli.returncode == 2
    assert http["detail"] in cli.stderr, (http["detail"], cli.stderr)  # the same sentence, the same field
    hint = "did you mean 'leg_lengths'" if spoil is _typo else "Kelvin"
    assert hint in http["detail"] and hint in cli.stderr


def test_a_pose_in_metres_is_named_as_such_by_both(client, tmp_path):
    from app.core.formats import sanitize
    from factors.solve.pipeline import calibrate

    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=30, seed=6)
    result = calibrate(c.session)
    (tmp_path / "r.json").write_text(json.dumps(sanitize(result.to_dict())))
    (tmp_path / "p.json").write_text(json.dumps({"poses": [[0.001, 0.0, 0.5641, 0, 0, 0]]}))
    cli = _cli("ik", "--model", "r.json", "--poses", "p.json", cwd=tmp_path)
    assert cli.returncode == 2 and "looks like metres" in cli.stderr, cli.stderr
    from tests.app.api.test_routes import _succeeded

    _, job_id, _ = _succeeded(client, c, "metres")
    r = client.post(f"/v1/calibrations/{job_id}/inverse-kinematics", json={"poses": [[0.001, 0.0, 0.5641, 0, 0, 0]]})
    assert r.status_code == 422 and r.json()["detail"] in cli.stderr


def test_messages_name_no_internal_field(client, tmp_path):
    from app.core.formats import sanitize
    from factors.options import CalibrationOptions
    from factors.solve.pipeline import calibrate

    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=30, seed=7)
    (tmp_path / "a.json").write_text(json.dumps(sanitize(calibrate(c.session).to_dict())))
    wider = calibrate(c.session, CalibrationOptions(scale_factors=True))
    (tmp_path / "b.json").write_text(json.dumps(sanitize(wider.to_dict())))
    cli = _cli("compare", "a.json", "b.json", cwd=tmp_path)
    assert cli.returncode == 2 and "b.parameters" not in cli.stderr and "not comparable" in cli.stderr, cli.stderr
    cli = _cli("export", "a.json", "--format", "compensation", "--reference-pose", "0,0,0.564,0,0,0", cwd=tmp_path)
    assert "allow_outside_limits" not in cli.stderr  # export has no such option


def test_a_409_on_a_gate_failure_says_why_and_what_to_change(client):
    from app.core.formats import sanitize
    from app.db.models import CalibrationJob
    from factors.solve.pipeline import calibrate
    from tests.conftest import corrupted_session

    result = calibrate(corrupted_session())
    a = client.post("/v1/actuators", json={"name": "gate", "geometry": "paper"}).json()["id"]
    sid = client.post(f"/v1/actuators/{a}/sessions", json=corrupted_session().to_dict()).json()["id"]
    job_id = client.post(f"/v1/sessions/{sid}/calibrations").json()["id"]
    with client.app.state.sessionmaker() as db:
        job = db.get(CalibrationJob, job_id)
        job.status, job.result = "failed", sanitize(result.to_dict())
        job.error = {"title": "Calibration not usable", "detail": "; ".join(result.quality.reasons), "field": "quality"}
        db.commit()
    r = client.post(f"/v1/calibrations/{job_id}/inverse-kinematics", json={"poses": [[0, 0, 564.124, 0, 0, 0]]})
    assert r.status_code == 409
    assert "quality gate" in r.json()["detail"] and "rejected as outliers" in r.json()["detail"]
    assert "quality_gate false" in r.json()["detail"]  # what to change


def test_the_login_page_says_where_the_token_is_and_there_is_a_favicon(client):
    page = client.get("/login")
    assert "data/api_token" in page.text and "SUBCAL_API_TOKEN" in page.text
    icon = client.get("/favicon.ico")
    assert icon.status_code == 200 and icon.headers["content-type"] == "image/png" and icon.content[:4] == b"\x89PNG"


def _excel_csv(doc, headers) -> bytes:
    rows = [";".join(headers)]
    for s in doc["samples"]:
        rows.append(";".join(f"{v:.6f}".replace(".", ",") for v in s["leg_lengths"] + s["pose"]))
    return ("\r\n".join(rows) + "\r\n").encode("cp1252")


EXCEL_HEADERS = [
    "Leg 1 [mm]",
    "Leg 2 [mm]",
    "Leg 3 [mm]",
    "Leg 4 [mm]",
    "Leg 5 [mm]",
    "Leg 6 [mm]",
    "X (mm)",
    "Y (mm)",
    "Z (mm)",
    "Roll [°]",
    "Pitch [°]",
    "Yaw [°]",
]


CSV_OPTIONS = ("--geometry", "paper", "--position-sigma-mm", "0.0167", "--orientation-sigma-deg", "0.00167")


def test_csv_as_excel_writes_it_is_read_and_said_so(client, tmp_path):
    data = _excel_csv(_session_doc(), EXCEL_HEADERS)  # Windows-1252 (the degree sign), ; and decimal commas
    (tmp_path / "excel.csv").write_bytes(data)
    cli = _cli("calibrate", "excel.csv", "--geometry", "paper", cwd=tmp_path)
    assert cli.returncode == 2 and "--position-sigma-mm" in cli.stderr and "--geometry and" not in cli.stderr
    cli = _cli("calibrate", "excel.csv", *CSV_OPTIONS, "-o", "r.json", cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    assert "Windows-1252" in cli.stderr and "CSV UTF-8" in cli.stderr
    a = client.post("/v1/actuators", json={"name": "excel", "geometry": "paper"}).json()["id"]
    r = client.post(
        f"/v1/actuators/{a}/sessions",
        content=data,
        headers={"content-type": "text/csv"},
        params={"position_mm": 0.0167, "orientation_deg": 0.00167},
    )
    assert r.status_code == 201 and any("Windows-1252" in w for w in r.json()["warnings"]), r.text


def test_unknown_csv_headers_name_the_column_map(tmp_path):
    headers = [*EXCEL_HEADERS[:9], "Azimuth", "Pitch", "Yaw"]
    (tmp_path / "odd.csv").write_bytes(_excel_csv(_session_doc(), headers))
    cli = _cli("calibrate", "odd.csv", *CSV_OPTIONS, cwd=tmp_path)
    assert cli.returncode == 2 and "missing ['roll']" in cli.stderr and "--csv-columns" in cli.stderr, cli.stderr


def test_an_extra_spreadsheet_column_is_ignored_and_named_by_both(client, tmp_path):
    doc = _session_doc()
    headers = [*EXCEL_HEADERS, "Bemerkung"]  # a remarks column, as an operator adds one in Excel
    rows = _excel_csv(doc, EXCEL_HEADERS).decode("cp1252").split("\r\n")
    rows = [f"{rows[0]};Bemerkung"] + [f"{row};gut" for row in rows[1:] if row]
    data = ("\r\n".join(rows) + "\r\n").encode("cp1252")
    assert rows[0].split(";") == headers
    (tmp_path / "remarks.csv").write_bytes(data)
    cli = _cli("calibrate", "remarks.csv", *CSV_OPTIONS, "-o", "r.json", cwd=tmp_path)
    said = "columns ['Bemerkung'] are not session columns: ignored"
    assert cli.returncode == 0 and said in cli.stderr, cli.stderr  # was refused: "unknown ['Bemerkung']"
    a = client.post("/v1/actuators", json={"name": "remarks", "geometry": "paper"}).json()["id"]
    r = client.post(
        f"/v1/actuators/{a}/sessions",
        params={"position_mm": 0.0167, "orientation_deg": 0.00167},
        content=data,
        headers={"content-type": "text/csv"},
    )
    assert r.status_code == 201 and said in r.json()["warnings"], r.text


def test_the_same_session_given_twice_is_refused_naming_the_files(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps(_session_doc()))
    (tmp_path / "copy.json").write_text(json.dumps(_session_doc()))
    cli = _cli("calibrate", "s.json", "copy.json", cwd=tmp_path)
    assert cli.returncode == 2, cli.stderr  # was accepted with a warning, predicting a better accuracy
    assert "copy.json: samples[0]: repeats s.json: samples[0]" in cli.stderr and "counted twice" in cli.stderr


def test_an_empty_body_and_a_five_joint_geometry_are_worded_alike_by_both(client, tmp_path):
    (tmp_path / "empty.json").write_text("")
    cli = _cli("calibrate", "empty.json", cwd=tmp_path)
    a = client.post("/v1/actuators", json={"name": "empty", "geometry": "paper"}).json()["id"]
    http = client.post(f"/v1/actuators/{a}/sessions", content=b"", headers={"content-type": "application/json"})
    said = "is empty: expected a Session JSON object or CSV"
    assert cli.returncode == 2 and said in cli.stderr, cli.stderr  # was "invalid JSON at line 1 column 1"
    assert http.status_code == 422 and said in http.json()["detail"]
    five = PAPER.geometry.to_dict()
    five["platform_joints"] = five["platform_joints"][:5]
    (tmp_path / "five.json").write_text(json.dumps(five))
    (tmp_path / "poses.json").write_text(json.dumps({"poses": [[0, 0, 564.124, 0, 0, 0]]}))
    cli = _cli("ik", "--model", "five.json", "--poses", "poses.json", cwd=tmp_path)
    http = client.post("/v1/actuators", json={"name": "five", "geometry": five})
    said = "platform_joints: expected shape [6, 3] in mm, got [5, 3]"
    assert cli.returncode == 2 and said in cli.stderr, cli.stderr
    assert http.status_code == 422 and said in http.json()["detail"], http.text  # was "at least 6 items (and 7 more)"
    assert http.json()["field"] == "geometry.platform_joints"
