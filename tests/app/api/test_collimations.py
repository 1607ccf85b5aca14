"""Collimation models over REST (app/api/routes/collimations.py) and the client (app/client_collimations.py): CSV
with unit hints and averaged temperature columns fitted and stored, listed beside the actuator's calibrations,
read back, reported; the command table from a calibration and a collimation of the same actuator as JSON and CSV;
bad input refused with 422 naming the field and nothing stored."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.local_server import TOKEN
from factors.collimation.simulate import simulate_collimation
from tests.app.live import paper_session_doc


def _csv(sim, um: bool = True) -> str:
    """The simulated rows as an observatory exports them: z in micrometres, tilts in arcsec, two sensors."""
    d = sim.data
    lines = ["EL (deg),T1 (C),T2 (C),Time,X (mm),Y (mm),Z (um),tilt x (arcsec),tilt y (arcsec),comment"]
    for k in range(d.n_rows):
        z = d.values["z_mm"][k] * (1000 if um else 1)
        lines.append(
            f"{d.elevation_deg[k]:.6f},{d.temperature_c[k] - 0.5:.6f},{d.temperature_c[k] + 0.5:.6f},{d.time_s[k]:.3f},"
            f"{d.values['x_mm'][k]:.6f},{d.values['y_mm'][k]:.6f},{z:.6f},{d.values['rx_deg'][k] * 3600:.6f},"
            f"{d.values['ry_deg'][k] * 3600:.6f},ok"
        )
    return "\n".join(lines) + "\n"


def _count(client, path: str) -> int:
    return len(client.get(path).json())


def test_a_csv_export_is_fitted_stored_listed_and_reported(client):
    sim = simulate_collimation(100, seed=21)
    actuator = client.post("/v1/actuators", json={"name": "colli", "geometry": "paper"}).json()["id"]
    r = client.post(
        f"/v1/actuators/{actuator}/collimations",
        params={"temperature_columns": "T1 (C),T2 (C)", "terms": "auto"},
        content=_csv(sim),
        headers={"content-type": "text/csv"},
    )
    assert r.status_code == 201, r.text
    model = r.json()["model"]
    assert set(model["axes"]) == {"x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg"}
    assert sorted(model["outliers"]) == np.flatnonzero(sim.bad).tolist()
    z = model["axes"]["z_mm"]  # micrometres and arcseconds converted: the truth in mm and deg
    assert z["coefficients"]["cos_el"] == pytest.approx(
        sim.truth["z_mm"]["cos_el"], abs=4 * z["standard_errors"]["cos_el"]
    )
    assert "candidates" in z and any("['comment'] are not collimation columns" in w for w in model["warnings"])
    assert r.headers["location"] == f"/v1/collimations/{r.json()['id']}"
    listed = client.get(f"/v1/actuators/{actuator}/collimations").json()
    assert [c["id"] for c in listed] == [r.json()["id"]] and listed[0]["n_outliers"] == len(model["outliers"])
    assert client.get(f"/v1/collimations/{r.json()['id']}").json()["model"] == model
    report = client.get(f"/v1/collimations/{r.json()['id']}/report")
    assert report.status_code == 200 and report.text.count("data:image/png") == 5  # a figure per axis
    assert "rows set aside (red crosses)" in report.text and "candidates cross-validation compared" in report.text
    assert client.post("/login", data={"token": TOKEN}, follow_redirects=False).status_code in (200, 303)
    page = client.get(f"/ui/actuators/{actuator}", headers={"Authorization": ""}).text
    assert "Collimation models" in page and f'href="/v1/collimations/{r.json()["id"]}/report"' in page


def test_the_command_table_comes_from_a_calibration_and_a_collimation_of_the_actuator(client):
    from sqlalchemy import update

    from app.db import crud
    from app.db.models import CalibrationJob
    from app.services.summary import result_summary
    from factors.solve.pipeline import calibrate
    from kinematics.session import Session

    actuator = client.post("/v1/actuators", json={"name": "table", "geometry": "paper"}).json()["id"]
    session = client.post(f"/v1/actuators/{actuator}/sessions", json=paper_session_doc(60, seed=22)).json()["id"]
    job = client.post(f"/v1/sessions/{session}/calibrations", json={}).json()["id"]
    result = calibrate(Session.from_dict(paper_session_doc(60, seed=22)))  # what the worker would store
    with client.app.state.sessionmaker() as db:
        done = {"status": "succeeded", "result": result.to_dict(), "summary": result_summary(result)}
        db.execute(update(CalibrationJob).where(CalibrationJob.id == job).values(**done))
        db.commit()
        assert crud.get_calibration(db, job).status == "succeeded"
    sim = simulate_collimation(80, seed=23)
    colli = client.post(f"/v1/actuators/{actuator}/collimations", json=sim.data.to_dict()).json()["id"]
    query = {"calibration_id": job, "collimation_id": colli, "elevations": "20:80:20", "temperatures": "0,10"}
    table = client.get(f"/v1/actuators/{actuator}/command-table", params=query)
    assert table.status_code == 200, table.text
    rows = table.json()["rows"]
    assert len(rows) == 8 and all(row["sigma_l1"] > 0 for row in rows)
    assert table.json()["polynomial"]["l1"]["max_error_mm"] < 1e-3
    csv = client.get(f"/v1/actuators/{actuator}/command-table", params={**query, "format": "csv"})
    assert csv.headers["content-type"].startswith("text/csv") and csv.text.count("\n") == 9
    assert csv.text.splitlines()[0].startswith("elevation_deg,temperature_c,x_mm")
    other = client.post("/v1/actuators", json={"name": "other", "geometry": "paper"}).json()["id"]
    wrong = client.get(f"/v1/actuators/{other}/command-table", params=query)
    assert wrong.status_code == 422 and wrong.json()["field"] == "calibration_id"
    far = client.get(f"/v1/actuators/{actuator}/command-table", params={**query, "elevations": "20:80:20,"})
    assert far.status_code == 422 and far.json()["field"] == "elevations"


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("EL (deg),T (C),Z (furlong)\n30,5,1\n", "header"),
        ("EL (deg),T (C),Z (mm)\n30,5,1\n40,5,nan\n", "rows[1].z_mm"),
        ("EL (deg),T (C),Z (mm)\n30,5,1\n40,5\n", "rows[1]"),
        ("T (C),Z (mm)\n5,1\n", "header"),
    ],
)
def test_bad_collimation_data_is_refused_naming_the_field_and_nothing_is_stored(client, body, field):
    actuator = client.post("/v1/actuators", json={"name": f"bad {field}", "geometry": "paper"}).json()["id"]
    r = client.post(f"/v1/actuators/{actuator}/collimations", content=body, headers={"content-type": "text/csv"})
    assert r.status_code == 422 and r.json()["field"] == field, r.text
    assert _count(client, f"/v1/actuators/{actuator}/collimations") == 0
