"""Inverse and forward kinematics of a calibration with the backlash term over HTTP (app.api.routes.calibrations)
and in the interactive pool (app.jobs.interactive): the approach is an option, said in the answer."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.formats import sanitize
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level
from kinematics.simulate_mismatch import draw_truth, simulate_mismatch_campaign

POSES = [[0, 0, 564.124, 0, 0, 0], [1, 0, 565, 0, 0, 0], [0, 0, 564.124, 0, 0, 0]]


@pytest.fixture(scope="module")
def played():
    p = PRESETS["paper"]
    truth = draw_truth(p.geometry, "backlash", 0, 0.03)
    c = simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), truth, ((45.0, 10.0),), n_samples=50, seed=0
    )
    return c.sessions[0], calibrate(c.sessions[0], CalibrationOptions(terms=["backlash"]))


def _stored(client, session, result) -> int:
    from app.db.models import CalibrationJob

    a = client.post("/v1/actuators", json={"name": "played", "geometry": "paper"}).json()["id"]
    sid = client.post(f"/v1/actuators/{a}/sessions", json=session.to_dict()).json()["id"]
    job_id = client.post(f"/v1/sessions/{sid}/calibrations").json()["id"]
    with client.app.state.sessionmaker() as db:
        job = db.get(CalibrationJob, job_id)
        job.status, job.result = "succeeded", sanitize(result.to_dict())
        db.commit()
    return job_id


def test_ik_over_http_commands_the_backlash_for_the_approach_asked(client, played):
    session, result = played
    job_id = _stored(client, session, result)
    ik = f"/v1/calibrations/{job_id}/inverse-kinematics"
    sequence = client.post(ik, json={"poses": POSES}).json()
    assert sequence["leg_terms"]["approach"] == "sequence"
    legs = np.array(sequence["leg_lengths"])
    # the same pose reached from above (row 3, after row 2's longer legs) and first (row 1, counted 0)
    np.testing.assert_allclose((legs[0] - legs[2]) * result.model.length_scales, -result.backlash_mm, atol=1e-9)
    below = client.post(ik, json={"poses": POSES, "approach": "below"}).json()
    np.testing.assert_allclose(np.array(below["leg_lengths"])[0], np.array(below["leg_lengths"])[2], atol=1e-12)
    fk = client.post(
        f"/v1/calibrations/{job_id}/forward-kinematics", json={"leg_lengths": below["leg_lengths"], "approach": "below"}
    ).json()
    np.testing.assert_allclose(fk["poses"], POSES, atol=1e-6)
    r = client.post(ik, json={"poses": POSES, "approach": "sideways"})
    assert r.status_code == 422 and "approach" in str(r.json())
    r = client.post(ik, json={"poses": POSES, "previous_leg_lengths": [600.0] * 5})
    assert r.status_code == 422 and "previous_leg_lengths" in str(r.json())


def test_the_pool_path_commands_what_the_request_thread_does(client, played):
    from app.jobs.interactive import kinematics_document

    session, result = played
    job_id = _stored(client, session, result)
    inline = client.post(
        f"/v1/calibrations/{job_id}/inverse-kinematics",
        json={"poses": POSES, "approach": "sequence", "previous_leg_lengths": [650.0] * 6},
    ).json()
    doc = sanitize(result.to_dict())
    options = {
        "allow_outside_limits": False,
        "leg_terms": doc["leg_terms"],
        "approach": "sequence",
        "previous_leg_lengths": [650.0] * 6,
    }
    pooled = kinematics_document("ik", doc["model"], POSES, options)
    np.testing.assert_array_equal(pooled["leg_lengths"], inline["leg_lengths"])
    assert pooled["leg_terms"] == {k: v for k, v in inline["leg_terms"].items() if v is not None}  # the schema's nulls


def test_a_calibration_with_pitch_and_stroke_is_served_and_commands_its_terms(client):
    """The Result's leg_terms block (pitch lead, stroke range, [sin, cos] and [u, u^2] estimates) passes the
    public schema, and IK over HTTP commands the terms as the use case does (same numbers)."""
    from app.services import use_cases
    from factors.result.document import CalibrationResult

    p = PRESETS["paper"]
    truth = draw_truth(p.geometry, "pitch", 1, 0.03)
    c = simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), truth, ((45.0, 10.0),), n_samples=50, seed=1
    )
    options = CalibrationOptions(terms=["pitch", "stroke"], pitch_lead_mm=5.0, drop_unsupported_terms=False)
    result = calibrate(c.sessions[0], options)  # the stroke term kept though this machine has no stroke error
    job_id = _stored(client, c.sessions[0], result)
    r = client.get(f"/v1/calibrations/{job_id}")
    assert r.status_code == 200, r.text
    block = r.json()["result"]["leg_terms"]
    assert block["pitch_lead_mm"] == 5.0 and len(block["stroke_range_mm"]) == 6
    assert np.array(block["estimates"]["pitch_mm"]).shape == (6, 2) == np.array(block["estimates"]["stroke_mm"]).shape
    answer = client.post(f"/v1/calibrations/{job_id}/inverse-kinematics", json={"poses": POSES}).json()
    assert answer["leg_terms"]["terms"] == ["pitch", "stroke"]
    stored = CalibrationResult.from_dict(r.json()["result"])
    inline = use_cases.inverse_kinematics(stored.model, np.array(POSES), leg_terms=stored.leg_correction())
    np.testing.assert_allclose(answer["leg_lengths"], inline["leg_lengths"], atol=1e-9)
