"""Live campaigns over the service (docs/live-campaign.md): the loop closed with the simulator through the client,
bad samples refused with nothing stored, a restart losing nothing, concurrent posts serialised, and finishing
giving the batch calibration of the same samples."""

from __future__ import annotations

import concurrent.futures

import httpx
import numpy as np
import pytest

from app.client import Subcal, SubcalError
from benchmarks.local_server import TOKEN, Server
from factors.live.simulation import commanded
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.rotations import poses_deg_to_rad
from kinematics.session import Session
from kinematics.simulate import noise_for_level

NOISE = noise_for_level("mid")
PRIORS = {"platform_joints_mm": 0.58, "base_joints_mm": 0.58, "length_offsets_mm": 0.58}


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("campaigns"), SUBCAL_WORKERS="1") as server:
        yield server


def measure(truth, next_poses_deg, rng, spoil: int | None = None, nominal=None) -> list[dict]:
    """Each pose commanded by the nominal, reached by the truth, read with the declared noise (and a 6-sigma
    impulse)."""
    nominal = nominal or PRESETS["paper" if truth.stroke_mm is None else "large-stroke"].geometry
    legs, q = commanded(nominal, truth, poses_deg_to_rad(np.array(next_poses_deg, float)))
    measured = q + rng.standard_normal(q.shape) * NOISE.pose_sigmas
    if spoil is not None:
        measured[spoil, 0] += 6 * NOISE.position_mm
    deg = np.c_[measured[:, :3], np.rad2deg(measured[:, 3:])]
    return [{"leg_lengths": l.tolist(), "pose": p.tolist()} for l, p in zip(legs, deg, strict=True)]


def test_a_campaign_runs_to_its_target_and_finishes_into_the_batch_calibration(srv):
    geometry = PRESETS["large-stroke"].geometry
    truth = geometry.with_parameters(np.random.default_rng(3).uniform(-0.5, 0.5, 42))
    rng = np.random.default_rng(4)
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("live", "large-stroke", priors=PRIORS)["id"]
        campaign = api.start_campaign(actuator, NOISE.to_dict(), target_position_mm=0.03, batch=4, max_poses=120)
        first = campaign["answer"]["next_poses"]
        assert len(first) >= 9 and campaign["answer"]["done"] is False
        low, high = geometry.stroke_mm[:, 0], geometry.stroke_mm[:, 1]
        while not campaign["answer"]["done"]:
            poses = campaign["answer"]["next_poses"]
            legs = leg_lengths(geometry, poses_deg_to_rad(np.array(poses)))
            assert np.all((legs >= low) & (legs <= high)), "a suggested pose leaves the declared stroke"
            campaign = api.add_measurements(campaign["id"], measure(truth, poses, rng))
        answer = campaign["answer"]
        assert answer["reason"].startswith("target reached") and answer["predicted_position_mm"] <= 0.03
        assert answer["noise_learned"] and answer["next_poses"] == []
        assert [p["n_samples"] for p in campaign["history"]] == sorted(p["n_samples"] for p in campaign["history"])
        assert api.campaigns(actuator)[0]["id"] == campaign["id"]
        finished = api.finish_campaign(campaign["id"])
        assert finished["status"] == "succeeded"
        requirement = finished["result"]["accuracy"]["requirement"]  # the target is the finished calibration's
        assert requirement["required_position_mm"] == 0.03 and requirement["meets"] is True
        stored = api.session(finished["session_id"])
        session = Session.from_dict(stored["document"])
        batch = calibrate(session, CalibrationOptions(priors=PRIORS))
        served = {p["name"]: p for p in finished["result"]["parameters"]}
        for p in batch.to_dict()["parameters"]:  # the same pipeline on the same samples: the same figures
            assert served[p["name"]]["value"] == pytest.approx(p["value"], rel=1e-9, abs=1e-12)
            assert served[p["name"]]["std"] == pytest.approx(p["std"], rel=1e-9, abs=1e-12)
        with pytest.raises(SubcalError) as err:
            api.add_measurements(campaign["id"], measure(truth, first[:1], rng))
        assert err.value.status == 409 and "finished already" in err.value.detail  # a state conflict, not bad input
    with httpx.Client(base_url=srv.url) as c:
        cookie = c.post("/login", data={"token": TOKEN}).cookies["subcal_session"]
    with httpx.Client(base_url=srv.url, cookies={"subcal_session": cookie}) as c:
        page = c.get(f"/ui/actuators/{actuator}").text
    assert "Live campaigns" in page and f"campaign {campaign['id']}: predicted command error" in page
    assert 'stroke-dasharray="6 4"><title>target 0.03 mm' in page


def test_a_spoiled_reading_is_flagged_in_its_answer_and_asked_again(srv):
    geometry = PRESETS["paper"].geometry
    truth = geometry.with_parameters(np.random.default_rng(5).uniform(-1, 1, 42))
    rng = np.random.default_rng(6)
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("spoiled", "paper")["id"]
        campaign = api.start_campaign(actuator, NOISE.to_dict(), target_position_mm=0.005, batch=4)
        for _ in range(4):  # the first design and two batches: the noise is learned
            campaign = api.add_measurements(campaign["id"], measure(truth, campaign["answer"]["next_poses"], rng))
        n = campaign["n_samples"]
        poses = campaign["answer"]["next_poses"]
        campaign = api.add_measurements(campaign["id"], measure(truth, poses, rng, spoil=1))
        flagged = [o["index"] for o in campaign["answer"]["outliers"]]
        assert n + 1 in flagged, campaign["answer"]["outliers"]
        again = next(o for o in campaign["answer"]["outliers"] if o["index"] == n + 1)["pose"]
        assert np.allclose(campaign["answer"]["next_poses"][0], again, atol=0.1)  # asked first


def test_bad_samples_are_refused_naming_the_sample_and_nothing_is_stored(srv):
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("refusals", "large-stroke")["id"]
        campaign = api.start_campaign(actuator, NOISE.to_dict(), target_position_mm=0.02)
        good = measure(PRESETS["large-stroke"].geometry, campaign["answer"]["next_poses"][:2], np.random.default_rng(0))
        bad = [good[0], {**good[1], "leg_lengths": [2000.0] * 6}]
        with pytest.raises(SubcalError) as err:
            api.add_measurements(campaign["id"], bad)
        assert err.value.status == 422 and "samples[1]" in (err.value.field or "") + err.value.detail
        assert api.campaign(campaign["id"])["n_samples"] == 0
        with pytest.raises(SubcalError) as err:
            api.start_campaign(actuator, NOISE.to_dict())
        assert err.value.status == 422 and "target" in err.value.detail


def test_concurrent_posts_are_serialised_and_a_restart_loses_nothing(srv):
    geometry = PRESETS["paper"].geometry
    with Subcal(srv.url, TOKEN) as api:
        actuator = api.create_actuator("concurrent", "paper")["id"]
        campaign = api.start_campaign(actuator, NOISE.to_dict(), target_position_mm=0.01, batch=2)
        poses = campaign["answer"]["next_poses"]
        batches = [measure(geometry, [p], np.random.default_rng(k)) for k, p in enumerate(poses)]

        def post(samples):
            with Subcal(srv.url, TOKEN) as own:
                return own.add_measurements(campaign["id"], samples)["n_samples"]

        with concurrent.futures.ThreadPoolExecutor(4) as pool:
            counts = sorted(pool.map(post, batches))
        assert counts == list(range(1, len(poses) + 1))  # each post saw all before it
        before = api.campaign(campaign["id"])
    srv.stop()
    srv.start()
    with Subcal(srv.url, TOKEN) as api:
        after = api.campaign(campaign["id"])
    assert after["n_samples"] == len(poses) and after["answer"] == before["answer"]


def test_the_cli_refuses_a_bad_sample_naming_the_file_and_sample_and_keeps_the_campaign(tmp_path):
    import json
    import subprocess
    import sys

    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "app", "campaign", *args], cwd=tmp_path, capture_output=True, text=True
        )

    assert run("start", "--preset", "large-stroke", "--target-position-mm", "0.02", "-o", "c.json").returncode == 0
    before = (tmp_path / "c.json").read_text()
    (tmp_path / "bad.json").write_text(
        json.dumps({"samples": [{"leg_lengths": [700.0] * 5 + [2000.0], "pose": [0, 0, 740, 0, 0, 0]}]})
    )
    p = run("add", "c.json", "bad.json")
    assert p.returncode == 2 and "bad.json: samples[0].leg_lengths[5]" in p.stderr and "stroke" in p.stderr
    assert (tmp_path / "c.json").read_text() == before


def test_the_answers_learned_noise_is_not_held_to_the_declared_bounds():
    """A learned sigma may lie below what a declaration may say (kinematics.noise.MIN_SIGMA): the answer's schema
    takes it as measured, where the declared noise's (NoiseDoc) would refuse it and the answer would fail."""
    from app.api.schemas.campaigns import LearnedNoise
    from kinematics.noise import MIN_SIGMA, NoiseDoc

    learned = {"position_mm": MIN_SIGMA / 10, "orientation_deg": 2e-7, "leg_length_mm": 0.0}
    assert LearnedNoise.model_validate(learned).position_mm == MIN_SIGMA / 10
    with pytest.raises(ValueError):
        NoiseDoc.model_validate(learned)
