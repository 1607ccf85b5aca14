"""The documentation runs as written: the README's example and every `sh` block of docs/campaign.md."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.local_server import TOKEN, Server

ROOT = Path(__file__).resolve().parents[2]


def _blocks(path: Path, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", path.read_text(), re.S)


def _env(tmp_path: Path) -> dict[str, str]:
    # `subcal` on the PATH is this interpreter's console script, as after `. .venv/bin/activate`
    bin_dir = str(Path(sys.executable).parent)
    return {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "OPENBLAS_NUM_THREADS": "1", "HOME": str(tmp_path)}


def test_readme_example_runs_as_written(tmp_path):
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Five-line example", 1)[1].split("```", 2)[1]
    lines = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert all(line.startswith("subcal ") for line in lines)
    for line in lines:
        p = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
        assert p.returncode == 0, (line, p.stderr)
    assert (tmp_path / "r.html").exists() and (tmp_path / "poses.json").exists()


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
