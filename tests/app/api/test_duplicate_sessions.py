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


def test_two_processes_removing_one_session_or_calibrating_it_meanwhile_stay_consistent(two_servers):
    """Two DELETEs of one used session: one 200, one 409, one entry in the history. A DELETE of an unused session
    racing with a calibration of it: either the erase wins (the calibration 409/404) or the calibration does (the
    session kept, marked removed); never a 5xx, never a job on an erased session."""
    a, b = two_servers
    with a.client() as ca, b.client() as cb:
        actuator = ca.post("/v1/actuators", json={"name": f"rm-{a.port}", "geometry": "paper"}).json()["id"]
        used = upload(ca, actuator, paper_session_doc(seed=80)).json()["id"]
        assert ca.post(f"/v1/sessions/{used}/calibrations").status_code == 202
        won, lost = race([lambda c=c: c.delete(f"/v1/sessions/{used}", params={"reason": "r"}) for c in (ca, cb)])
        assert (won.status_code, lost.status_code) == (200, 409), (won.text, lost.text)
        changes = ca.get(f"/v1/actuators/{actuator}/changes").json()
        assert [c["target"] for c in changes] == [f"session {used}"]
        for attempt in range(3):
            sid = upload(ca, actuator, paper_session_doc(seed=81 + attempt)).json()["id"]
            answers = race(
                [
                    lambda: ca.delete(f"/v1/sessions/{sid}", params={"reason": "r"}),  # noqa: B023
                    lambda: cb.post(f"/v1/sessions/{sid}/calibrations"),  # noqa: B023
                ]
            )
            codes = {r.request.method: r.status_code for r in answers}
            assert all(code < 500 for code in codes.values()), [(r.status_code, r.text) for r in answers]
            removal = next(r for r in answers if r.request.method == "DELETE").json()
            if codes["POST"] == 202:  # the calibration won: the session is kept, marked removed
                assert removal["erased"] is False and ca.get(f"/v1/sessions/{sid}").json()["removed_at"]
            else:
                assert codes["POST"] in (404, 409) and removal["erased"] is True
                assert ca.get(f"/v1/sessions/{sid}").status_code == 404
