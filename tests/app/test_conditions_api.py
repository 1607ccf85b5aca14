"""Campaigns across elevation and temperature over HTTP and the Python client (live server, SQLite)."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics.geometry import PRESETS
from kinematics.metrics import commanded_pose_errors_at
from kinematics.rotations import poses_rad_to_deg
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign
from tests.local_server import TOKEN, Server

PROTOCOL = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("srv-conditions")).start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def campaign():
    p = PRESETS["paper"]
    return simulate_conditions_campaign(p.geometry, p.workspace, noise_for_level("mid"), PROTOCOL, seed=8)


def test_multi_session_calibration_with_terms_commands_at_conditions(server, campaign):
    from app.client import Subcal, SubcalError

    with Subcal(server.url, TOKEN) as api:
        actuator = api.create_actuator("conditions campaign", "paper")["id"]
        ids = [api.upload_session(actuator, s.to_dict())["id"] for s in campaign.sessions]
        job = api.calibrate_sessions(actuator, ids, {"terms": ["gravity", "thermal"]}, timeout=120)
        assert job["status"] == "succeeded", job.get("error")
        assert job["session_ids"] == ids
        result = job["result"]
        assert result["conditions"]["terms"] == ["gravity", "thermal"]
        assert all(t["supported"] for t in result["conditions"]["tests"])
        assert [s["n_samples"] for s in result["sessions"]] == [30] * 4
        # command the held-out poses at their conditions and measure them on the true machine
        session, poses = campaign.held_out[0], campaign.held_out_poses[0]
        at = {"elevation_deg": 30.0, "temperature_c": 12.0}
        legs = np.array(api.inverse_kinematics(job["id"], poses_rad_to_deg(poses).tolist(), conditions=at))
        reached = campaign.true_terms.static_from_commands(campaign.truth, legs, session.conditions)
        from kinematics.forward import forward_kinematics

        fk = forward_kinematics(campaign.truth, reached, initial=poses)
        error = np.linalg.norm(fk.poses[:, :3] - poses[:, :3], axis=1)
        static_error, _ = commanded_pose_errors_at(
            campaign.truth.__class__.from_dict(result["model"]),
            None,
            campaign.truth,
            campaign.true_terms,
            poses,
            session.conditions,
        )
        assert error.mean() < 0.02 and error.mean() < static_error.mean() / 3
        back = api.forward_kinematics(job["id"], legs.tolist(), conditions=at)
        np.testing.assert_allclose(np.array(back["poses"]), poses_rad_to_deg(poses), atol=1e-6)
        assert back["conditions"]["note"] == "commanded at the given conditions"
        # without conditions: at the reference, said so
        r = api._json(
            "POST", f"/v1/calibrations/{job['id']}/inverse-kinematics", json={"poses": [[0, 0, 564.124, 0, 0, 0]]}
        )
        assert "reference conditions" in r["conditions"]["note"]
        assert "compensation" in api.model(job["id"], "compensation")
        assert "Conditions" in api.report(job["id"])
        for body, field in (
            ({"sessions": [ids[0], 10_000]}, "sessions[1]"),
            ({"sessions": [ids[0], ids[0]]}, "sessions"),
            ({"sessions": ids, "options": {"terms": ["wind"]}}, "options.terms"),
        ):
            try:
                api._json("POST", f"/v1/actuators/{actuator}/calibrations", json=body)
            except SubcalError as exc:
                assert exc.status == 422 and exc.field.startswith(field), (exc.field, exc.detail)
            else:
                raise AssertionError(f"accepted {body}")
        # two elevations cannot identify gravity: the job fails and says why
        failed = api.calibrate_sessions(actuator, ids[:2], {"terms": ["gravity"]}, timeout=120)
        assert failed["status"] == "failed" and "three or more distinct elevations" in failed["error"]["detail"]
        try:
            api.inverse_kinematics(
                job["id"], [[0, 0, 564.124, 0, 0, 0]], conditions={"elevation_deg": 30, "temperature_c": 290}
            )
        except SubcalError as exc:
            assert exc.status == 422 and "temperature_c" in exc.field
        else:
            raise AssertionError("a temperature in Kelvin was accepted")
