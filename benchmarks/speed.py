"""``subcal bench speed``: calibration time against sample count, side by side with scipy.

Same data for both (docs/formats.md accuracy protocol, scale 1, mid noise,
3-sigma reading); subcal robust includes the covariance, scipy ``least_squares(
loss="huber")`` (see :mod:`benchmarks.baselines`: residuals and Jacobian from one
warm-started FK per evaluation) does not. Two views: the library calls in this
process, and end to end as a user runs them (``subcal calibrate S.json`` against
``python -m benchmarks.scipy_baseline S.json``, process start, imports, reading
and writing included). Ratios are what count: this machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.baselines import scipy_huber
from benchmarks.common import Progress, best_time, emit, machine
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

SAMPLE_COUNTS = (50, 200, 1000, 2000, 5000)
QUICK_COUNTS = (50, 200)


def end_to_end(n: int, repeat: int = 3) -> dict:
    """Best wall time of ``subcal calibrate`` and of the scipy script on one n-sample session file."""
    preset = PRESETS["paper"]
    c = simulate_campaign(preset.geometry, preset.workspace, noise_for_level("mid", 3), n_samples=n, seed=n)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "s.json"
        session.write_text(json.dumps(c.session.to_dict()))
        commands = {
            "subcal_cli_s": [sys.executable, "-m", "app", "calibrate", str(session), "-o", str(Path(tmp) / "r.json")],
            "scipy_script_s": [
                sys.executable,
                "-m",
                "benchmarks.scipy_baseline",
                str(session),
                "-o",
                str(Path(tmp) / "e.json"),
            ],
        }
        out: dict = {"samples": n}
        for name, command in commands.items():
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                subprocess.run(command, env=env, check=True, capture_output=True)
                best = min(best, time.perf_counter() - t0)
            out[name] = best
    out["ratio"] = out["subcal_cli_s"] / out["scipy_script_s"]
    return out


def run(counts=SAMPLE_COUNTS) -> dict:
    """Time subcal robust and scipy Huber on the same sessions of each size."""
    preset = PRESETS["paper"]
    rows = []
    progress = Progress(len(counts), "bench speed")
    for n in counts:
        c = simulate_campaign(preset.geometry, preset.workspace, noise_for_level("mid", 3), n_samples=n, seed=n)
        repeat = 5 if n <= 1000 else 2
        calibrate(c.session)  # warm caches and imports
        t_subcal, result = best_time(lambda c=c: calibrate(c.session), repeat=repeat)
        t_scipy, _ = best_time(lambda c=c: scipy_huber(c.session), repeat=repeat)
        rows.append(
            {
                "samples": n,
                "subcal_robust_s": t_subcal,
                "scipy_huber_s": t_scipy,
                "ratio": t_subcal / t_scipy,
                "subcal_ms_per_sample": 1e3 * t_subcal / n,
                "subcal_stages_s": result.timings_s,
            }
        )
        progress.step()
    progress.close()
    e2e = end_to_end(max(counts), repeat=3 if max(counts) >= 1000 else 1)
    return {"machine": machine(), "rows": rows, "end_to_end": e2e}


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        "## Calibration speed (`subcal bench speed`)",
        "",
        f"Machine: {r['machine']}; BLAS single-threaded; best of 2-5 runs, same data for both.",
        "subcal robust = Huber and Tukey IRLS, GTSAM LM, GTSAM Marginals (covariance included);",
        'scipy = `least_squares(loss="huber")` on whitened pose residuals with the analytic Jacobian.',
        "",
        "| samples | subcal robust | scipy Huber | subcal / scipy | subcal per sample |",
        "|---:|---:|---:|---:|---:|",
    ]
    for row in r["rows"]:
        lines.append(
            f"| {row['samples']:,} | {row['subcal_robust_s'] * 1e3:.1f} ms | {row['scipy_huber_s'] * 1e3:.1f} ms "
            f"| {row['ratio']:.2f} | {row['subcal_ms_per_sample']:.3f} ms |"
        )
    e = r["end_to_end"]
    lines += [
        "",
        f"End to end as a user runs it, {e['samples']:,} samples (best of 3 process runs): `subcal calibrate` "
        f"{e['subcal_cli_s']:.2f} s, the scipy script {e['scipy_script_s']:.2f} s, ratio {e['ratio']:.2f}.",
        "",
        "Targets: 50 samples <= 50 ms including covariance; 5,000 samples end to end in at most half of the scipy "
        "script's time (ratio <= 0.5); growth linear in samples (per-sample cost flat).",
    ]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(QUICK_COUNTS if args.quick else SAMPLE_COUNTS)
    return emit(args, "speed", r, markdown(r))
