"""The CLI through subprocess, as a user runs it (README.md, CLI)."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest


def run(*args, cwd, stdin=None):
    return subprocess.run(
        [sys.executable, "-m", "app", *args], cwd=cwd, input=stdin, capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    p = run(
        "simulate",
        "--preset",
        "paper",
        "--samples",
        "50",
        "--seed",
        "1",
        "-o",
        "s.json",
        "--truth",
        "t.json",
        "--validation",
        "v.json",
        cwd=d,
    )
    assert p.returncode == 0, p.stderr
    return d


def test_presets(tmp_path):
    p = run("presets", cwd=tmp_path)
    assert p.returncode == 0
    presets = json.loads(p.stdout)
    assert presets[0]["name"] == "paper" and presets[0]["geometry"]["home_height"] == 564.124


def test_simulate_writes_valid_session(campaign):
    s = json.loads((campaign / "s.json").read_text())
    assert len(s["samples"]) == 50 and s["geometry"] == {"preset": "paper"}
    assert s["noise"]["position_mm"] == pytest.approx(0.05 / 3)
    from kinematics.session import Session

    Session.from_dict(s)
    t = json.loads((campaign / "t.json").read_text())
    assert len(t["parameters"]) == 42


def test_ik_fk_round_trip(campaign, tmp_path):
    poses = {"poses": [[0, 0, 564.124, 0, 0, 0], [10, -20, 590, 1.5, -2.0, 3.0], [-50, 50, 514.124, 5, 5, -5]]}
    (tmp_path / "p.json").write_text(json.dumps(poses))
    p = run("ik", "--model", "paper", "--poses", "p.json", "-o", "l.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    p = run("fk", "--model", "paper", "--leg-lengths", "l.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["converged"] == [True, True, True]
    np.testing.assert_allclose(out["poses"], poses["poses"], atol=1e-9)


def test_calibrate_validate_report(campaign):
    p = run(
        "calibrate",
        "s.json",
        "-o",
        "r.json",
        "--report",
        "r.html",
        "--validation",
        "v.json",
        "--truth",
        "t.json",
        cwd=campaign,
    )
    assert p.returncode == 0, p.stderr
    r = json.loads((campaign / "r.json").read_text())
    assert r["converged"] and len(r["covariance"]) == 42
    val = r["validation"]
    assert val["basis"] == "truth"
    assert val["position_mm"]["mean"] < 0.05 < val["nominal"]["position_mm"]["mean"]
    html = (campaign / "r.html").read_text()
    assert html.count("data:image/png;base64,") >= 5
    # the calibrated model drives ik directly
    (campaign / "p.json").write_text(json.dumps({"poses": [[0, 0, 564.124, 0, 0, 0]]}))
    p = run("ik", "--model", "r.json", "--poses", "p.json", cwd=campaign)
    assert p.returncode == 0
    p = run("validate", "r.json", "v.json", "--truth", "t.json", "--json", cwd=campaign)
    assert p.returncode == 0, p.stderr
    v = json.loads(p.stdout)
    assert v["position_mm"]["mean"] == pytest.approx(val["position_mm"]["mean"])
    p = run("validate", "r.json", "v.json", "--json", cwd=campaign)
    assert json.loads(p.stdout)["basis"] == "measured"
    # for a person: a few lines, before and after; the full document with -o
    p = run("validate", "r.json", "v.json", "--truth", "t.json", "-o", "full.json", cwd=campaign)
    lines = p.stdout.splitlines()
    assert len(lines) <= 4 and lines[0].startswith("held-out accuracy on 30 poses"), p.stdout
    assert f"after mean {v['position_mm']['mean']:.4g}" in lines[1] and "before mean" in lines[1]
    assert json.loads((campaign / "full.json").read_text())["position_mm"] == v["position_mm"]
    assert "full.json" in p.stderr
    p = run("report", "r.json", "-o", "again.html", cwd=campaign)
    assert p.returncode == 0 and (campaign / "again.html").exists() and "-> again.html" in p.stderr


def test_calibrate_from_stdin_and_csv(campaign):
    s = json.loads((campaign / "s.json").read_text())
    p = run("calibrate", "-", "--method", "least-squares", cwd=campaign, stdin=json.dumps(s))
    # least squares keeps the session's 5 % impulses: the residuals do not fit the declared noise (exit 3)
    assert p.returncode == 3 and "the declared noise does not fit the data" in p.stderr, p.stderr
    assert json.loads(p.stdout)["method"] == "least-squares"  # the result is written all the same
    rows = ["l1,l2,l3,l4,l5,l6,x,y,z,roll,pitch,yaw"]
    rows += [",".join(str(v) for v in smp["leg_lengths"] + smp["pose"]) for smp in s["samples"]]
    (campaign / "s.csv").write_text("\n".join(rows) + "\n")
    p = run(
        "calibrate",
        "s.csv",
        "--geometry",
        "paper",
        "--position-sigma-mm",
        "0.0167",
        "--orientation-sigma-deg",
        "0.00167",
        "-o",
        "rc.json",
        cwd=campaign,
    )
    assert p.returncode == 0, p.stderr


@pytest.mark.parametrize(
    ("args", "files", "needle"),
    [
        (["ik", "--model", "paper", "--poses", "p.json"], {"p.json": '{"poses": [[1, 2, 3]]}'}, "poses[0]"),
        (["ik", "--model", "paper", "--poses", "p.json"], {"p.json": '{"poses": [[0,0,564,0,0,NaN]]}'}, "NaN"),
        (["ik", "--model", "nope", "--poses", "p.json"], {"p.json": '{"poses": [[0,0,564,0,0,0]]}'}, "nope"),
        (
            ["fk", "--model", "paper", "--leg-lengths", "l.json"],
            {"l.json": '{"leg_lengths": [[10,10,657,657,657,657]]}'},
            "leg_lengths[0]",
        ),
        (["simulate", "--preset", "hexapod"], {}, "unknown preset"),
        (["calibrate", "missing.json"], {}, "file not found"),
        (
            ["calibrate", "s.json"],
            {
                "s.json": '{"geometry": "paper", "noise": {"position_mm": 0.01, '
                '"orientation_deg": 0.001}, "samples": [{"leg_lengths": [1,2], "pose": [0,0,564,0,0,0]}]}'
            },
            "samples[0].leg_lengths",
        ),
        (["calibrate", "s.json"], {"s.json": "{not json"}, "invalid JSON"),
    ],
)
def test_bad_input_exit_2_with_one_line(tmp_path, args, files, needle):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    p = run(*args, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert "Traceback" not in p.stderr


def test_design_feeds_ik(tmp_path):
    p = run(
        "design",
        "--preset",
        "paper",
        "--samples",
        "20",
        "--scale",
        "0.5",
        "--candidates",
        "400",
        "-o",
        "d.json",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    assert "designed 20 poses (d-optimal) -> d.json" in p.stderr  # says what was written where
    d = json.loads((tmp_path / "d.json").read_text())
    assert len(d["poses"]) == 20 and d["predicted_rms_position_error_mm"] > 0
    p = run("ik", "--model", "paper", "--poses", "d.json", cwd=tmp_path)
    assert p.returncode == 0 and len(json.loads(p.stdout)["leg_lengths"]) == 20
    p = run("design", "--samples", "3", cwd=tmp_path)
    assert p.returncode == 2 and "--samples: at least 7 poses" in p.stderr  # the option the user typed


def test_compare_and_report_with_drift(campaign):
    p = run("compare", "r.json", "r.json", cwd=campaign)
    if p.returncode != 0:  # r.json is written by test_calibrate_validate_report
        pytest.skip("needs r.json")
    d = json.loads(p.stdout)
    assert d["mahalanobis"] == 0.0 and d["changed"] is False
    p = run("report", "r.json", "--previous", "r.json", "-o", "drift.html", cwd=campaign)
    assert p.returncode == 0 and "Drift since the previous calibration" in (campaign / "drift.html").read_text()
    p = run("compare", "r.json", "s.json", cwd=campaign)
    assert p.returncode == 2 and "s.json" in p.stderr


def test_a_calibration_the_gate_rejects_exits_3_and_still_writes_result_and_report(tmp_path):
    import numpy as np

    from kinematics.geometry import PRESETS
    from kinematics.session import Noise
    from kinematics.simulate import simulate_campaign
    from tests.conftest import corrupted_session

    paper = PRESETS["paper"]
    c = simulate_campaign(paper.geometry, paper.workspace, Noise(0.0167, 0.00167), n_samples=30, scale=0.1, seed=3)
    doc = c.session.to_dict()
    for sample in doc["samples"]:
        sample["pose"][3:] = np.deg2rad(sample["pose"][3:]).tolist()  # radians where degrees belong
    (tmp_path / "rad.json").write_text(json.dumps(doc))
    p = run("calibrate", "rad.json", "-o", "rad-r.json", cwd=tmp_path)
    assert p.returncode == 2 and "radians" in p.stderr, p.stderr  # refused before solving
    (tmp_path / "s.json").write_text(json.dumps(corrupted_session().to_dict()))
    p = run("calibrate", "s.json", "-o", "r.json", "--report", "r.html", cwd=tmp_path)
    assert p.returncode == 3, p.stderr
    assert "not usable" in p.stderr and "rejected as outliers" in p.stderr
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["quality"]["usable"] is False
    assert "NOT USABLE" in (tmp_path / "r.html").read_text()
    p = run("calibrate", "s.json", "-o", "r2.json", "--no-quality-gate", cwd=tmp_path)
    assert p.returncode == 0 and json.loads((tmp_path / "r2.json").read_text())["quality"]["reasons"]


def test_register_and_validate_with_reregistration(tmp_path):
    from dataclasses import replace

    import numpy as np

    from kinematics.inverse import leg_lengths
    from kinematics.simulate import add_measurement_noise
    from kinematics.transforms import invert, matrix_pose, pose_matrix
    from tests.factors.result.test_registration import _tracker_campaign

    tracker, _, truth, _, X, Y, targets = _tracker_campaign(5)
    (tmp_path / "s.json").write_text(json.dumps(tracker.to_dict()))
    X2 = pose_matrix(np.r_[150.0, 60.0, -30.0, 0.01, 0.02, -0.01]) @ X
    M2 = invert(X2) @ pose_matrix(targets) @ Y
    noisy, _ = add_measurement_noise(matrix_pose(M2), tracker.noise, np.random.default_rng(3), 0.0)
    day2 = replace(tracker, leg_lengths=leg_lengths(truth, targets), poses=noisy)
    (tmp_path / "d2.json").write_text(json.dumps(day2.to_dict()))
    assert run("calibrate", "s.json", "-o", "r.json", cwd=tmp_path).returncode == 0
    p = run("register", "r.json", "d2.json", "-o", "r2.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "re-registered the tracker on 30 samples" in p.stderr
    stale = json.loads(run("validate", "r.json", "d2.json", "--json", cwd=tmp_path).stdout)
    fresh = json.loads(run("validate", "r.json", "d2.json", "--reregister", "--json", cwd=tmp_path).stdout)
    assert fresh["position_mm"]["mean"] < 0.05 < stale["position_mm"]["mean"]
    few = replace(day2, leg_lengths=day2.leg_lengths[:4], poses=day2.poses[:4])
    (tmp_path / "few.json").write_text(json.dumps(few.to_dict()))
    p = run("register", "r.json", "few.json", cwd=tmp_path)
    assert p.returncode == 2 and "at least 6 poses" in p.stderr


def test_a_report_says_it_is_rendering_on_a_terminal_and_nothing_in_a_pipe(tmp_path):
    import os
    import pty

    session = tmp_path / "s.json"
    p = run("simulate", "--preset", "paper", "--samples", "30", "--seed", "3", "-o", str(session), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert run("calibrate", str(session), "-o", str(tmp_path / "r.json"), cwd=tmp_path).returncode == 0
    piped = run("report", str(tmp_path / "r.json"), "-o", str(tmp_path / "r.html"), cwd=tmp_path)
    assert piped.returncode == 0 and "rendering" not in piped.stderr  # a pipe (a log) gets no progress
    primary, secondary = pty.openpty()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "app", "report", str(tmp_path / "r.json"), "-o", str(tmp_path / "t.html")],
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=secondary,
            timeout=300,
        )
        os.close(secondary)
        said = b""
        while True:
            try:
                chunk = os.read(primary, 4096)
            except OSError:
                break
            if not chunk:
                break
            said += chunk
    finally:
        os.close(primary)
    assert proc.returncode == 0 and b"rendering the report" in said, said  # was silent for 11.6 s


def test_campaign_start_takes_the_noise_in_mm_and_deg_as_rest_does(tmp_path):
    p = run(
        "campaign", "start", "--target-position-mm", "0.02", "--position-sigma-mm", "0.02",
        "--orientation-sigma-deg", "0.002", "-o", "c.json", cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    noise = json.loads((tmp_path / "c.json").read_text())["noise"]
    assert noise["position_mm"] == 0.02 and noise["orientation_deg"] == 0.002  # was only --noise-level
    p = run(
        "campaign", "start", "--target-position-mm", "0.02", "--position-sigma-mm", "0.02", "-o", "d.json", cwd=tmp_path
    )
    assert p.returncode == 2 and "--orientation-sigma-deg" in p.stderr
    assert "1-sigma position noise, mm" in run("campaign", "start", "--help", cwd=tmp_path).stdout


def test_campaign_run_and_finish_print_the_final_verdict_against_the_target(campaign, tmp_path):
    target = ("--target-position-mm", "0.015")
    p = run("campaign", "run", "--simulate", "random", *target, "--result", "r.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert re.search(r"subcal: target reached: 0\.01\d* vs 0\.015 mm", p.stderr), p.stderr
    assert "the required 0.015 mm" not in p.stderr  # said once, by the line above (the accuracy line said it too)
    requirement = json.loads((tmp_path / "r.json").read_text())["accuracy"]["requirement"]
    assert requirement["required_position_mm"] == 0.015 and requirement["meets"] is True
    # finished early: 20 of the 50 simulated samples against a target of 0.005 mm
    p = run("campaign", "start", "--target-position-mm", "0.005", "-o", "c.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    samples = json.loads((campaign / "s.json").read_text())["samples"][:20]
    (tmp_path / "first.json").write_text(json.dumps({"samples": samples}))
    assert run("campaign", "add", "c.json", "first.json", cwd=tmp_path).returncode == 0
    p = run("campaign", "finish", "c.json", "--session", "cs.json", "-o", "cr.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert re.search(r"TARGET MISSED: 0\.0\d+ vs 0\.005 mm", p.stderr), p.stderr
    assert "finished before the campaign was done" in p.stderr
    assert json.loads((tmp_path / "cr.json").read_text())["accuracy"]["requirement"]["meets"] is False


def test_campaign_run_takes_a_truth_file_naming_actuator_errors(tmp_path):
    (tmp_path / "t.json").write_text(json.dumps({"actuator_errors": [{"kind": "backlash", "size": 0.03}]}))
    p = run("campaign", "run", "--simulate", "t.json", "--target-position-mm", "0.02", "--seed", "1", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    reason = json.loads(p.stdout)["reason"]
    assert reason.startswith("the target needs a term the model lacks") and "backlash" in reason, reason
    (tmp_path / "bad.json").write_text(json.dumps({"actuator_errors": [{"kind": "pitch", "size": "0.03 mm"}]}))
    p = run("campaign", "run", "--simulate", "bad.json", "--target-position-mm", "0.02", cwd=tmp_path)
    assert p.returncode == 2 and "bad.json: actuator_errors[0].size: expected a finite number (mm)" in p.stderr
    assert "Traceback" not in p.stderr
