"""Schemathesis against the OpenAPI schema of a running server: no 5xx, every response as documented.

Deterministic generation with a bounded number of examples per operation, on
loopback only. The counts go into BENCHMARKS.md (fuzzing section).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

from benchmarks.local_server import TOKEN, Server, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

MAX_EXAMPLES = 15  # per operation: ~650 requests (30 took 147 s of a 15-minute suite)
CHECKS = "not_a_server_error,response_schema_conformance,status_code_conformance,content_type_conformance"


def test_schemathesis_finds_no_server_error(tmp_path):
    st = shutil.which("st") or str(Path(sys.executable).parent / "st")
    srv = Server(tmp_path, SUBCAL_WORKERS="1").start()
    try:
        paper = PRESETS["paper"]
        doc = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), seed=4).session.to_dict()
        with srv.client() as c:  # something to find behind the ids the fuzzer tries
            a = c.post("/v1/actuators", json={"name": "fuzz", "geometry": "paper"}).json()["id"]
            sid = c.post(f"/v1/actuators/{a}/sessions", json=doc).json()["id"]
            wait_for_job(c, c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
        p = subprocess.run(
            [
                st,
                "run",
                f"{srv.url}/openapi.json",
                "-H",
                f"Authorization: Bearer {TOKEN}",
                "-n",
                str(MAX_EXAMPLES),
                "--generation-deterministic",
                "-c",
                CHECKS,
                "--request-timeout",
                "30",
            ],
            capture_output=True,
            text=True,
            timeout=900,
            cwd=tmp_path,
        )
        summary = re.search(r"(\d+) generated, (\d+) passed", p.stdout)
        assert p.returncode == 0, p.stdout[-4000:]
        assert summary and int(summary.group(1)) > 250 and summary.group(1) == summary.group(2), p.stdout[-2000:]
        with srv.client() as c:
            assert c.get("/health").json()["status"] == "ok"
    finally:
        srv.stop()
    log = (tmp_path / next(f for f in Path(tmp_path).iterdir() if f.name.startswith("server-")).name).read_text()
    assert '"unhandled error"' not in log
