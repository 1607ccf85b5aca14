"""``subcal bench memory``: a session at the sample limit (100,000) calibrates within 15 s and 1 GiB RSS.

Runs the calibration in a fresh subprocess and reads its peak resident set size
(``ru_maxrss``), so that nothing else in this process counts.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from benchmarks.common import emit, machine

CHILD = """
import json, resource, sys, time
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign
from factors.solve.pipeline import calibrate
n = int(sys.argv[1])
p = PRESETS["paper"]
c = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=n, seed=1)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
r = calibrate(c.session)
seconds = time.perf_counter() - t0
print(json.dumps({"samples": n, "seconds": seconds, "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "rss_before_solve_mib": before / 1024, "converged": r.converged, "stages_s": r.timings_s}))
"""


def run(samples: int) -> dict:
    """Peak RSS of one robust calibration of ``samples`` samples."""
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(samples)],
        capture_output=True,
        text=True,
        check=True,
        env={"OPENBLAS_NUM_THREADS": "1", **__import__("os").environ},
    )
    return {"machine": machine(), **json.loads(p.stdout.strip().splitlines()[-1])}


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    return f"""## Memory at the sample limit (`subcal bench memory`)

Machine: {r["machine"]}. One robust calibration (covariance included) of a simulated session of
{r["samples"]:,} samples in a fresh process: peak RSS {r["peak_rss_mib"]:.0f} MiB (target <= 1024 MiB;
{r["rss_before_solve_mib"]:.0f} MiB before the solve), {r["seconds"]:.1f} s (target <= 15 s), converged: {r["converged"]}.
Stages (s): {", ".join(f"{k} {v:.1f}" for k, v in r["stages_s"].items())}.
"""


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(5000 if args.quick else 100_000)
    return emit(args, "memory", r, markdown(r))
