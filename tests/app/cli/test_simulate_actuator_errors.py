"""``subcal simulate --actuator-errors``: a session measured on a machine whose legs err (app.cli.simulate)."""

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
