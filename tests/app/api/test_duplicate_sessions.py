"""The same measurements are stored once per actuator (app.db.crud.create_session, the sessions' unique digest):
a second upload of identical samples answers 409 naming the stored session, whatever the format, noise or
metadata, and stores nothing; two processes racing with the same upload store one. On the main of 2026-12-18
the second upload was stored and a calibration of both counted the evidence twice."""

from __future__ import annotations

from tests.app.live import paper_session_doc, race, upload


def _sessions(c, actuator: int) -> list[dict]:
    return c.get(f"/v1/actuators/{actuator}/sessions").json()


def _csv(doc: dict) -> str:
    rows = ["l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw"]
    rows += [",".join(repr(v) for v in [*s["leg_lengths"], *s["pose"]]) for s in doc["samples"]]
    return "\n".join(rows) + "\n"


def test_identical_samples_uploaded_again_answer_409_naming_the_stored_session(client):
    a = client.post("/v1/actuators", json={"name": "once", "geometry": "paper"}).json()["id"]
    doc = paper_session_doc(seed=31)
    first = upload(client, a, doc)
    assert first.status_code == 201, first.text
    stored = first.json()["id"]
    noisier = {**doc, "noise": {**doc["noise"], "position_mm": 2 * doc["noise"]["position_mm"]}, "metadata": {"x": 1}}
    reordered = {**doc, "samples": doc["samples"][::-1]}
    for body in (doc, noisier, reordered):
        again = upload(client, a, body)
        assert again.status_code == 409, again.text
        assert f"session {stored} (/v1/sessions/{stored})" in again.json()["detail"]
    as_csv = upload(
        client, a, None, content=_csv(doc), headers={"Content-Type": "text/csv"},
        params={"position_mm": doc["noise"]["position_mm"], "orientation_deg": doc["noise"]["orientation_deg"]},
    )  # fmt: skip
    assert as_csv.status_code == 409 and f"session {stored}" in as_csv.json()["detail"], as_csv.text
    assert [s["id"] for s in _sessions(client, a)] == [stored]  # nothing more stored
    other = client.post("/v1/actuators", json={"name": "other", "geometry": "paper"}).json()["id"]
    assert upload(client, other, doc).status_code == 201  # another actuator's evidence
    fewer = {**doc, "samples": doc["samples"][:-1]}
    assert upload(client, a, fewer).status_code == 201  # not identical: combining them is refused at calibration


def test_two_processes_racing_with_the_same_upload_store_it_once(two_servers):
    a, b = two_servers
    with a.client() as ca, b.client() as cb:
        actuator = ca.post("/v1/actuators", json={"name": f"dup-{a.port}", "geometry": "paper"}).json()["id"]
        for attempt in range(3):
            doc = paper_session_doc(seed=40 + attempt)
            won, lost = race([lambda c=c, doc=doc: upload(c, actuator, doc) for c in (ca, cb)])
            assert (won.status_code, lost.status_code) == (201, 409), (won.text, lost.text)
            won, lost = won.json()["id"], lost.json()
            assert f"session {won} " in lost["detail"], lost
        assert len(_sessions(ca, actuator)) == 3
