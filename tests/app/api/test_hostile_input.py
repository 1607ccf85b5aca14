"""Hostile and odd input answered with a 4xx naming the field, never a 500: deep JSON, huge numbers, CR-only
CSV, deep metadata, infinite legs, strict CSV and query parameters, implausible geometries, odd names."""

from __future__ import annotations

import json

import pytest

from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign
from tests.app.live import paper_session_doc, upload

PAPER = PRESETS["paper"]


def test_deep_json_huge_integers_and_cr_only_csv(live, live_actuator):
    with live.client() as c:
        for depth in (5_000, 100_000):
            for body in ("[" * depth + "]" * depth, '{"a":' * depth + "1" + "}" * depth):
                r = c.post(
                    f"/v1/actuators/{live_actuator}/sessions",
                    content=body,
                    headers={"content-type": "application/json"},
                )
                assert r.status_code in (413, 422), r.status_code
        doc = paper_session_doc()
        for field in ("pose", "leg_lengths"):
            bad = json.loads(json.dumps(doc))
            text = json.dumps(bad).replace(str(bad["samples"][2][field][0]), "1" * 400, 1)
            r = c.post(
                f"/v1/actuators/{live_actuator}/sessions", content=text, headers={"content-type": "application/json"}
            )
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
            f"/v1/actuators/{live_actuator}/sessions",
            params={"position_mm": 0.0167, "orientation_deg": 0.00167},
            content="\r".join(rows),
            headers={"content-type": "text/csv; charset=utf-8"},
        )
        assert r.status_code == 201, r.text


def test_deep_metadata_is_refused_at_upload(live, live_actuator):
    for depth in (900, 20):  # beyond the JSON parser's nesting limit, and beyond the metadata's 8 levels
        doc = paper_session_doc()
        nested: dict = {}
        for _ in range(depth):
            nested = {"a": nested}
        doc["metadata"] = nested
        with live.client() as c:
            r = upload(c, live_actuator, doc)
            assert r.status_code == 422, r.text
            assert depth == 900 or r.json()["field"].startswith("metadata"), r.text


def test_infinite_legs_after_unit_conversion_are_refused(live, live_actuator):
    doc = paper_session_doc()
    doc["legs"] = {"unit": "count", "scale_mm_per_unit": [1e308] * 6}
    with live.client() as c:
        r = upload(c, live_actuator, doc)
        assert r.status_code == 422 and "leg_lengths" in r.json()["field"] and "finite" in r.json()["detail"]


def test_csv_and_query_strictness_and_field_paths(live, live_actuator):
    doc = paper_session_doc(seed=61)  # samples of its own: the same samples are stored once per actuator
    rows = [";".join(f"{v}".replace(".", ",") for v in s["leg_lengths"] + s["pose"]) for s in doc["samples"]]
    csv_body = "\ufeffL1;L2;L3;L4;L5;L6;X;Y;Z;Roll;Pitch;Yaw\n" + "\n".join(rows)
    params = {"position_mm": 0.0167, "orientation_deg": 0.00167}
    with live.client() as c:
        r = c.post(
            f"/v1/actuators/{live_actuator}/sessions",
            params=params,
            content=csv_body.encode(),
            headers={"content-type": "text/csv; charset=utf-8"},
        )
        assert r.status_code == 201, r.text
        dup = "l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw,x\n" + "1,2,3,4,5,6,7,8,9,10,11,12,13"
        r = c.post(
            f"/v1/actuators/{live_actuator}/sessions", params=params, content=dup, headers={"content-type": "text/csv"}
        )
        assert r.status_code == 422 and "twice" in r.json()["detail"]
        typo = "l1,l2,l3,l4,l5,l6,x,y,z,rol,pitch,yaw\n1,2,3,4,5,6,7,8,9,10,11,12"
        r = c.post(
            f"/v1/actuators/{live_actuator}/sessions", params=params, content=typo, headers={"content-type": "text/csv"}
        )
        assert r.status_code == 422 and "did you mean 'roll'" in r.json()["detail"]
        assert c.get("/v1/actuators", params={"limt": 5}).status_code == 422
        assert c.get(f"/v1/actuators/{live_actuator}", params={"verbose": 1}).json()["field"] == "verbose"
        bad = {"name": "paths", "geometry": {**PAPER.geometry.to_dict(), "platform_joints": [["a", 0, 0]] * 6}}
        assert c.post("/v1/actuators", json=bad).json()["field"] == "geometry.platform_joints[0][0]"
        r = c.post(f"/v1/actuators/{live_actuator}/designs", json={"samples": 20, "scale": 1e-300})
        assert r.status_code == 422 and r.json()["field"] == "scale"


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
def test_implausible_geometries_are_refused_quoting_the_value(client, geometry, field):
    doc = {**PAPER.geometry.to_dict(), **geometry}
    r = client.post("/v1/actuators", json={"name": f"odd-{field}", "geometry": doc})
    assert r.status_code == 422 and r.json()["field"].startswith(f"geometry.{field}"), r.text
    assert "e+" in r.json()["detail"] or "1e" in r.json()["detail"]  # the value sent is quoted


def test_a_pose_of_1e308_and_the_smallest_noise_are_answered_not_crashed(client):
    from factors.solve.pipeline import calibrate
    from kinematics.noise import MIN_SIGMA
    from kinematics.session import Noise, Session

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


@pytest.mark.parametrize(
    ("request_kwargs", "field"),
    [
        ({"json": {"name": "   ", "geometry": "paper"}}, "name"),
        ({"json": {"name": "QTT\u202e rotcelfer", "geometry": "paper"}}, "name"),
    ],
)
def test_blank_and_bidirectional_names_are_refused(client, request_kwargs, field):
    r = client.post("/v1/actuators", **request_kwargs)
    assert r.status_code == 422 and r.json()["field"] == field, r.text


def test_json_without_content_type_csv_parameters_on_json_and_huge_angles(client):
    import json

    r = client.post("/v1/actuators", content=json.dumps({"name": "no-type", "geometry": "paper"}))
    assert r.status_code == 201, r.text  # was a 422 naming no field
    a = r.json()["id"]
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=30, seed=3)
    r = client.post(f"/v1/actuators/{a}/sessions", json=c.session.to_dict(), params={"position_mm": 0.01})
    assert r.status_code == 422 and r.json()["field"] == "position_mm" and "text/csv" in r.json()["detail"]
    from tests.app.api.test_routes import _succeeded

    _, job_id, _ = _succeeded(client, c, "huge-angles")
    body = {"poses": [[0, 0, 564.124, 1e300, 0, 0]], "allow_outside_limits": True}
    r = client.post(f"/v1/calibrations/{job_id}/inverse-kinematics", json=body)
    assert r.status_code == 422 and r.json()["field"] == "poses[0]" and "does not apply" in r.json()["detail"]
