"""The documentation runs as written: the README's example and every `sh` block of docs/campaign.md."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.local_server import TOKEN, Server

ROOT = Path(__file__).resolve().parents[1]


def _blocks(path: Path, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", path.read_text(), re.S)


def _env(tmp_path: Path) -> dict[str, str]:
    # `subcal` on the PATH is this interpreter's console script, as after `. .venv/bin/activate`
    bin_dir = str(Path(sys.executable).parent)
    return {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "OPENBLAS_NUM_THREADS": "1", "HOME": str(tmp_path)}


def test_readme_example_runs_as_written_and_prints_what_it_quotes(tmp_path):
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Five-line example", 1)[1].split("```", 2)[1]
    rows = [line.split("#", 1) for line in block.strip().splitlines()]
    assert all(row[0].strip().startswith("subcal ") for row in rows)
    for row in rows:
        line = row[0].strip()
        p = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
        assert p.returncode == 0, (line, p.stderr)
        if line.startswith("subcal validate"):  # the figures the README quotes are the ones it prints
            quoted = re.findall(r"(\d+\.\d+) mm", row[1])
            assert len(quoted) == 2, row[1]
            assert f"before mean {quoted[0]}" in p.stdout and f"after mean {quoted[1]}" in p.stdout, p.stdout
    assert (tmp_path / "r.html").exists() and (tmp_path / "poses.json").exists()


def test_the_conditions_page_runs_as_written(tmp_path):
    script = "\n".join(_blocks(ROOT / "docs" / "conditions.md", "sh"))
    assert script.startswith("set -euo pipefail") and script.count("subcal ") >= 5
    p = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    summary = json.loads(p.stdout.splitlines()[0])
    assert summary["terms"] == ["gravity", "thermal"] and summary["supported"] == [True, True]
    assert summary["held_out_mm"] < 0.02  # "a few thousandths of a millimetre"
    assert '"commanded at the given conditions"' in p.stdout and "reference conditions" in p.stdout
    assert (tmp_path / "compensation.json").stat().st_size > 0


def test_the_conditions_design_blocks_run_as_written(tmp_path):
    plan, statics = _blocks(ROOT / "docs" / "conditions.md", "bash")
    p = subprocess.run(["bash", "-c", plan], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.count("elevation_deg") == 6  # four per-leg functions + 2 conditions
    assert "and 6 conditions (+1 held out)" in p.stderr
    p = subprocess.run(["bash", "-c", statics], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "'gravity-statics'" in p.stdout and "latin_hypercube" in p.stdout
    assert "for the full model: gravity 1-sigma" in p.stderr


def test_the_walkthrough_stops_at_once_and_says_why_without_a_token(tmp_path):
    first = _blocks(ROOT / "docs" / "campaign.md", "sh")[0]
    env = {k: v for k, v in _env(tmp_path).items() if k not in ("TOKEN", "SUBCAL_API_TOKEN", "SUBCAL_DIR")}
    p = subprocess.run(["bash", "-c", first + "\necho reached"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode != 0 and "reached" not in p.stdout and "no API token" in p.stderr, p.stderr
    (tmp_path / "checkout" / "data").mkdir(parents=True)
    (tmp_path / "checkout" / "data" / "api_token").write_text("from-the-file\n")
    env["SUBCAL_DIR"] = str(tmp_path / "checkout")
    p = subprocess.run(["bash", "-c", first + '\necho "$TOKEN"'], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.strip() == "from-the-file", p.stderr


@pytest.mark.skipif(not Path("/usr/bin/jq").exists() and os.environ.get("CI") != "true", reason="needs jq")
def test_campaign_walkthrough_runs_as_written(tmp_path):
    blocks = _blocks(ROOT / "docs" / "campaign.md", "sh")
    assert len(blocks) >= 8
    script = "set -euo pipefail\n" + "\n".join(blocks)
    srv = Server(tmp_path / "server", SUBCAL_WORKERS="1")
    (tmp_path / "server").mkdir()
    srv.start()
    try:
        env = {**_env(tmp_path), "SUBCAL": srv.url, "TOKEN": TOKEN}
        p = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    finally:
        srv.stop()
    assert "succeeded" in p.stdout and '"usable": true' in p.stdout
    out = p.stdout
    assert '"status": 422' in out and '"field": "geometry"' in out  # another geometry refused at upload
    assert '"status": 409' in out and "stored already as session" in out  # the same samples as CSV: counted once
    assert '"basis": "measured"' in out  # the held-out validation over HTTP
    assert '"leg": 3' in out and '"explains": true' in out  # the 0.2 mm slip attributed to leg 3
    assert '"field": "poses[0]"' in out and "subcal_model" in out  # IK refusal; the YAML export
    assert "three or more distinct elevations" in out  # gravity from two sessions refused
    assert '"terms":["gravity","thermal"]' in out.replace(" ", "").replace("\n", "")  # terms kept and tested
    assert '"note":"commanded at the given conditions"' in out  # jq -c of the IK answer
    for name in ("report.html", "report-http.html", "tracker-result-day2.json", "commands-calibrated.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    for name in ("report-conditions.html", "commands-30deg-12C.json", "compensation.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "Conditions: elevation and temperature" in (tmp_path / "report-conditions.html").read_text()


def test_the_live_campaign_blocks_run_as_written(tmp_path):
    block, actuators = _blocks(ROOT / "docs" / "live-campaign.md", "bash")
    p = subprocess.run(["bash", "-c", block], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    first = p.stdout.splitlines()[0].split(" ", 1)
    assert first[0] == "9" and first[1].startswith("learning the noise")  # the first design, measured
    assert '"reason": "target reached' in p.stdout and "samples, predicted" in p.stderr
    # a simulated machine with a play in its legs' nuts: the campaign names what the model lacks
    p = subprocess.run(["bash", "-c", actuators], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.startswith("the target needs a term the model lacks") and "backlash" in p.stdout


def test_the_backlash_block_of_the_estimator_page_runs_as_written(tmp_path):
    """docs/estimator.md, "Leg-space terms": a machine with play, calibrated with the term, commanded two ways."""
    (block,) = _blocks(ROOT / "docs" / "estimator.md", "bash")
    p = subprocess.run(["bash", "-c", block], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.startswith("['backlash'] {'backlash_mm': [-0.0")  # the play of 0.03 mm, a lag: k = -play
    assert "commands include the calibrated leg terms (backlash)" in p.stderr and "moving up to its command" in p.stderr


def test_the_collimation_walkthrough_runs_as_written(tmp_path):
    """docs/collimation.md: wavefront data in, a collimation model, a command table out."""
    script = "\n".join(_blocks(ROOT / "docs" / "collimation.md", "sh"))
    assert script.startswith("set -euo pipefail") and script.count("subcal ") >= 6
    p = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    predicted = json.loads(p.stdout.split("\n}\n", 1)[0] + "\n}")
    assert set(predicted) == {"x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg"} and predicted["z_mm"]["sigma"] < 0.02
    header = p.stdout.split("\n}\n", 1)[1].splitlines()[0]
    assert header.startswith("elevation_deg,temperature_c,x_mm") and header.endswith("sigma_l6")
    table = (tmp_path / "table.csv").read_text().splitlines()
    assert len(table) == 1 + 6 * 4  # 15:90:15 x 0:15:5
    legs = json.loads((tmp_path / "legs.json").read_text())
    assert max(legs[f"l{i}"]["max_error_mm"] for i in range(1, 7)) < 1e-3
    assert "set aside as bad solutions" in p.stderr and (tmp_path / "collimation.html").stat().st_size > 10_000
