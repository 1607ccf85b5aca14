"""``subcal simulate --actuator-errors``: a session measured on a machine whose legs err (app.cli.simulate), and
``subcal calibrate`` with the leg terms it asks for (app.cli.commands)."""

from __future__ import annotations

import json

import numpy as np

from tests.app.cli.test_commands import run


def test_a_malformed_truth_file_is_refused_naming_the_entry(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"actuator_errors": [{"kind": "backlash", "size": "0.03"}]}))
    p = run("simulate", "--actuator-errors", str(bad), "-o", str(tmp_path / "s.json"), cwd=tmp_path)
    assert p.returncode == 2 and "actuator_errors[0].size" in p.stderr and "mm" in p.stderr
    assert not (tmp_path / "s.json").exists()


def test_the_same_commands_reach_other_poses_on_a_machine_with_play(tmp_path):
    play = tmp_path / "play.json"
    play.write_text(json.dumps({"actuator_errors": [{"kind": "backlash", "size": 0.03}]}))
    for name, extra in (("plain", []), ("play", ["--actuator-errors", str(play)])):
        p = run(
            "simulate", "--samples", "30", "--seed", "2", *extra, "-o", str(tmp_path / f"{name}.json"), cwd=tmp_path
        )
        assert p.returncode == 0, p.stderr
    plain, played = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("plain", "play"))
    legs = [np.array([s["leg_lengths"] for s in doc["samples"]]) for doc in (plain, played)]
    np.testing.assert_array_equal(legs[0], legs[1])  # the commands sent are the same
    moved = np.abs(np.array([s["pose"][:3] for s in played["samples"]]) - [s["pose"][:3] for s in plain["samples"]])
    # the first sample sits at its commands, then each leg lags its move by the play
    assert moved[0].max() < 1e-9 and 1e-3 < moved[1:].max() < 0.1
    assert played["metadata"]["actuator_errors"][0]["kind"] == "backlash"


def test_calibrate_takes_the_pitch_term_with_its_lead_and_refuses_it_without(tmp_path):
    """``subcal calibrate --terms pitch`` needs ``--pitch-lead-mm`` (exit 2 naming the option, nothing written);
    with it the Result's leg_terms block carries the lead and the amplitudes."""
    pitch = tmp_path / "pitch.json"
    pitch.write_text(json.dumps({"actuator_errors": [{"kind": "pitch", "size": 0.03, "lead_mm": 5.0}]}))
    p = run("simulate", "--samples", "50", "--seed", "3", "--actuator-errors", str(pitch), "-o", "s.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    p = run("calibrate", "s.json", "--terms", "pitch", "-o", "r.json", cwd=tmp_path)
    assert p.returncode == 2 and "options.pitch_lead_mm" in p.stderr and not (tmp_path / "r.json").exists()
    p = run("calibrate", "s.json", "--terms", "pitch", "--pitch-lead-mm", "5", "-o", "r.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    block = json.loads((tmp_path / "r.json").read_text())["leg_terms"]
    assert block["terms"] == ["pitch"] and block["pitch_lead_mm"] == 5.0
    np.testing.assert_allclose(np.hypot(*np.array(block["estimates"]["pitch_mm"]).T), 0.03, atol=0.01)
