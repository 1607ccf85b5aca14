"""Sessions that cannot calibrate are refused at upload, nothing stored: too few samples, metres for mm,
implausible noise, a stroke that excludes home, coincident joints, legs outside the actuator's stroke."""

from __future__ import annotations

import pytest

from kinematics.geometry import PRESETS
from tests.app.live import paper_session_doc, upload

PAPER = PRESETS["paper"]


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
def test_sessions_that_cannot_calibrate_are_refused_at_upload(live, live_actuator, change, field):
    doc = paper_session_doc()
    change(doc)
    with live.client() as c:
        before = len(c.get(f"/v1/actuators/{live_actuator}/sessions").json())
        r = upload(c, live_actuator, doc)
        assert r.status_code == 422 and r.json()["field"].startswith(field), r.text
        assert len(c.get(f"/v1/actuators/{live_actuator}/sessions").json()) == before  # nothing stored


def test_legs_outside_the_actuators_stroke_are_refused_at_upload(live):
    with live.client() as c:
        geometry = {**PAPER.geometry.to_dict(), "stroke_mm": [600, 700]}
        a = c.post("/v1/actuators", json={"name": "short stroke", "geometry": geometry}).json()["id"]
        doc = paper_session_doc()
        del doc["geometry"]  # the live_actuator's
        r = upload(c, a, doc)
        assert r.status_code == 422 and "outside its declared stroke [600, 700]" in r.json()["detail"], r.text
        assert r.json()["field"].startswith("samples[")
