"""The interactive pool: a killed pool heals, a saturated one answers 503 with Retry-After, quick campaign work
is never starved by designs, and validation, registration and large kinematics run off the request thread."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks.local_server import _children
from kinematics.geometry import PRESETS

PAPER = PRESETS["paper"]


def test_a_killed_pool_heals_and_a_saturated_one_answers_503(live, live_actuator):
    with live.client() as c:
        before = set(_children(live.process.pid))
        assert c.post(f"/v1/actuators/{live_actuator}/designs", json={"samples": 10}).status_code == 200
        pool = [
            pid
            for pid in set(_children(live.process.pid)) - before
            if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
        ]
        assert pool
        for pid in pool:
            os.kill(pid, signal.SIGKILL)  # as the OOM killer would
        time.sleep(0.3)
        assert c.post(f"/v1/actuators/{live_actuator}/designs", json={"samples": 10}).status_code == 200  # was 500
        heavy = {"samples": 100, "candidates": 2000, "criterion": "validation"}  # the largest admitted
        answers = []

        def design():
            with live.client() as own:
                r = own.post(f"/v1/actuators/{live_actuator}/designs", json=heavy, timeout=120)
                answers.append((r.status_code, r.headers.get("retry-after")))

        threads = [threading.Thread(target=design) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert {code for code, _ in answers} <= {200, 503} and (200, None) in answers, answers
        assert all(retry for code, retry in answers if code == 503)  # 503 with Retry-After, never a 500
        assert c.post(f"/v1/actuators/{live_actuator}/designs", json={"samples": 10}).status_code == 200


def _succeeded_tracker(client):
    from tests.app.api.test_routes import _succeeded
    from tests.factors.result.test_registration import _tracker_campaign

    tracker, *_ = _tracker_campaign(4)

    class Campaign:
        session = tracker

    return _succeeded(client, Campaign, "tracker-off-thread")


def test_validation_registration_and_large_kinematics_run_off_the_request_thread(client, monkeypatch):
    from factors.result import registration
    from tests.factors.result.test_registration import _tracker_campaign

    a, job_id, _ = _succeeded_tracker(client)
    day2, *_ = _tracker_campaign(5)
    sid = client.post(f"/v1/actuators/{a}/sessions", json=day2.to_dict()).json()["id"]
    solved = []
    original = registration.reregister
    monkeypatch.setattr(registration, "reregister", lambda *a, **k: solved.append(1) or original(*a, **k))
    r = client.post(f"/v1/calibrations/{job_id}/registrations", json={"session_id": sid})
    assert r.status_code == 200 and solved == [1], (r.text, solved)  # solved once (was twice)
    r = client.post(f"/v1/calibrations/{job_id}/validations", json={"session_id": sid, "reregister": True})
    assert r.status_code == 200
    legs = np.full((5000, 6), 657.5)
    r = client.post(f"/v1/calibrations/{job_id}/forward-kinematics", json={"leg_lengths": legs.tolist()})
    assert r.status_code == 200
    assert client.pool.calls == ["registration_document", "validation_document", "kinematics_document"]


def test_limits_are_checked_before_forward_kinematics(client):
    from app.services import use_cases
    from kinematics.errors import InputError
    from kinematics.geometry import Geometry

    doc = PAPER.geometry.to_dict()
    doc["stroke_mm"] = [600.0, 720.0]
    model = Geometry.from_dict(doc)
    legs = np.full((100_000, 6), 5000.0)  # unreachable: the damped Newton would iterate on every row
    legs[0] = 657.5
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="stroke"):
        use_cases.forward_kinematics(model, legs)
    assert time.perf_counter() - t0 < 2.0  # was 30 s: the FK ran first


def test_campaign_updates_are_not_starved_by_two_designs(live, live_actuator):
    from tests.app.api.test_campaign_finish import NOISE, measured

    heavy = {"samples": 100, "candidates": 2000, "criterion": "validation"}
    answers = []

    def design():
        with live.client() as own:
            answers.append(own.post(f"/v1/actuators/{live_actuator}/designs", json=heavy, timeout=300).status_code)

    threads = [threading.Thread(target=design) for _ in range(2)]
    for t in threads:
        t.start()
    time.sleep(1.0)  # both designs admitted and running: the heavy lane is full
    with live.client() as c:
        started = c.post(
            f"/v1/actuators/{live_actuator}/campaigns", json={"noise": NOISE.to_dict(), "target_position_mm": 0.02}
        )
        assert started.status_code == 201, started.text  # was 503: both interactive processes busy
        campaign = started.json()
        posted = c.post(
            f"/v1/campaigns/{campaign['id']}/measurements",
            json={"samples": measured(campaign["answer"]["next_poses"], 1)},
        )
        assert posted.status_code == 200, posted.text
        busy = sum(t.is_alive() for t in threads)
    for t in threads:
        t.join()
    assert answers == [200, 200], answers
    assert busy >= 1, "the designs ended before the campaign was served: the check proved nothing"


def test_a_design_over_the_work_bound_is_refused_saying_what_fits(live, live_actuator):
    with live.client() as c:
        r = c.post(f"/v1/actuators/{live_actuator}/designs", json={"samples": 200, "candidates": 3000})
    assert r.status_code == 422, r.text
    assert "at most 1000 candidates for 200 samples" in r.json()["detail"]
