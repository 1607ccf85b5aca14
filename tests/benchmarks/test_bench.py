"""The benchmark commands: structure of their output, paired and reproducible trials."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from benchmarks import paper
from benchmarks.common import update_markdown_section


def _strip_times(r: dict) -> dict:
    for entry in r["cells"].values():
        for trial in entry["trials"]:
            for m in trial["methods"].values():
                m.pop("seconds", None)
        for m in entry["summary"].values():
            m.pop("mean_seconds", None)
    return r


def test_bench_paper_quick_json(tmp_path):
    out = tmp_path / "paper.json"
    p = subprocess.run(
        [sys.executable, "-m", "app", "bench", "paper", "--quick", "--trials", "2", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    ((key, cell),) = r["cells"].items()
    assert key == "table3|scale=1|mid|pm=3sigma" and len(cell["trials"]) == 2
    s = cell["summary"]
    assert set(paper.METHODS) | set(paper.BOUNDS) == set(s)
    for name in paper.METHODS:
        assert {"validation", "extrapolation", "failures", "mean_seconds"} <= set(s[name])
        assert {"mean", "std", "max"} == set(s[name]["validation"]["position_mm"])
    # on the same data, subcal robust beats the paper's traditional LM, and no estimator beats the bound by
    # more than two trials' sampling error allows (a bound broken by 30 % means the bound or the metric is wrong)
    for q in ("position_mm", "orientation_deg"):
        ours = s["subcal robust"]["validation"][q]["mean"]
        assert ours < s["traditional LM"]["validation"][q]["mean"]
        assert ours > 0.7 * s[paper.BOUND]["validation"][q]["mean"]
    assert "subcal robust / bound" in p.stdout


def test_parallel_equals_serial():
    serial = _strip_times(paper.run(2, quick=True, workers=1))
    parallel = _strip_times(paper.run(2, quick=True, workers=2))
    assert json.dumps(serial["cells"], sort_keys=True) == json.dumps(parallel["cells"], sort_keys=True)


def test_markdown_sections_are_replaced_in_place(tmp_path):
    path = tmp_path / "B.md"
    path.write_text("# Benchmarks\n\nintro\n")
    update_markdown_section(str(path), "x", "first")
    update_markdown_section(str(path), "y", "other")
    update_markdown_section(str(path), "x", "second")
    text = path.read_text()
    assert "first" not in text and text.count("second") == 1 and "other" in text and "intro" in text


@pytest.mark.parametrize(
    "which", ["kinematics", "speed", "conditions", "campaign", "heldout", "collimation", "actuators"]
)
def test_quick_benches_run(which, tmp_path):
    out = tmp_path / f"{which}.json"
    p = subprocess.run(
        [sys.executable, "-m", "app", "bench", which, "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["machine"]


def test_bench_adequacy_quick_states_every_case(tmp_path):
    """Every case of the section runs, and its target column is computed from the trials, not written."""
    from benchmarks.adequacy import cases

    out = tmp_path / "adequacy.json"
    p = subprocess.run(
        [sys.executable, "-m", "app", "bench", "adequacy", "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert [(c["case"], c["truth"]) for c in doc["cases"]] == [(c[0], c[1]) for c in cases(1)]
    for c in doc["cases"]:
        met = [0.7 <= r["ratio"] <= 1.5 or (r["adequate"] is False and bool(r["fired"])) for r in c["rows"]]
        assert c["target_share"] <= sum(met) / len(met) + 1e-12
    assert "| tracker_scale | 6 sessions, 50 ppm declared |" in p.stdout
    # the --terms auto rows: each trial's ratio from its own two held-out errors, the choice counted
    assert [a["truth"] for a in doc["auto"]] == ["control", "backlash", "pitch", "stroke", "stroke-cubic", "scale"]
    for a in doc["auto"]:
        for r in a["rows"]:
            assert r["auto_over_plain"] == r["actual_mm"] / r["plain_actual_mm"]
        assert sum(a["chosen"].values()) == a["trials"] == len(a["rows"])
    assert "| backlash | 2 |" in p.stdout


def test_realrig_gate_reports_a_refused_input_as_not_usable():
    # benchmarks/real_rig.py: the unit check refuses angles in radians before solving; the bench says so
    from benchmarks.real_rig import gate_cases

    good, radians, corrupted = gate_cases()
    assert good["usable"] and not corrupted["usable"] and corrupted["rejected_share"] > 0.2
    assert not radians["usable"] and radians["rejected_share"] is None
    assert radians["reasons"][0].startswith("refused: samples: the angles are in radians")
