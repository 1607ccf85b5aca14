"""Lists read stored summaries, never the stored bodies (sessions, results, raw uploads)."""

from __future__ import annotations

from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

PAPER = PRESETS["paper"]


def test_lists_do_not_read_stored_bodies(client):
    from app.db.models import CalibrationJob, MeasurementSession
    from app.services.summary import result_summary
    from factors.solve.pipeline import calibrate

    a = client.post("/v1/actuators", json={"name": "large-lists", "geometry": "paper"}).json()["id"]
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=50, seed=8)
    result = calibrate(c.session)
    big_result = result.to_dict()
    big_result["samples"] = big_result["samples"] * 2000  # 100,000 per-sample blocks
    big_session = c.session.to_dict()
    big_session["samples"] = big_session["samples"] * 2000
    with client.app.state.sessionmaker() as db:
        for _ in range(3):
            session = MeasurementSession(
                actuator_id=a,
                content_type="application/json",
                raw="x" * 10_000_000,
                document=big_session,
                n_samples=100_000,
            )
            db.add(session)
            db.flush()
            summary = result_summary(result)
            db.add(
                CalibrationJob(
                    session_id=session.id, actuator_id=a, status="succeeded", result=big_result, summary=summary
                )
            )
        db.commit()
    from sqlalchemy import event

    engine = client.app.state.engine
    loaded = []

    def record(_conn, _cursor, statement, *_args):
        loaded.append(statement)

    event.listen(engine, "after_cursor_execute", record)
    for url in (
        f"/v1/actuators/{a}/sessions",
        f"/v1/actuators/{a}/calibrations",
        f"/v1/actuators/{a}/drift?to_id=999999",
    ):
        r = client.get(url)
        assert r.status_code in (200, 404), r.text
    event.remove(engine, "after_cursor_execute", record)
    # the statements are the check (a time would be a timed unit test: it failed at 0.55 s on a loaded machine
    # with the bodies unread; the lists' speed is `subcal bench service`'s)
    statements = " ".join(loaded).lower()
    assert "calibrations.result" not in statements and "sessions.document" not in statements
    assert "sessions.raw" not in statements
