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

import numpy as np

from benchmarks.baselines import scipy_huber
from benchmarks.common import Progress, emit, machine
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

SAMPLE_COUNTS = (50, 200, 1000, 5000, 20000, 100_000)
QUICK_COUNTS = (50, 200)
LIMIT_ITERATIONS = 5  # the compute limit: this many vectorised Gauss-Newton iterations from the nominal


def compute_limit(session) -> float:
    """Wall time (s) of ``LIMIT_ITERATIONS`` linearise-and-solve steps of the numpy kernel on all samples from the
    nominal, at fixed unit weights: what any estimator of this model must at least spend."""
    from factors.options import CalibrationOptions
    from factors.solve.gauss_newton import Loss, solve
    from factors.solve.pipeline import build_problem

    problem = build_problem(session, CalibrationOptions())
    ones = Loss("fixed", weights=np.ones((session.n_samples, 6)))
    t0 = time.perf_counter()
    solve(problem, problem.initial_state(), ones, tol=0.0, max_linearizations=LIMIT_ITERATIONS)
    return time.perf_counter() - t0


def _timed(fn, repeat: int) -> tuple[float, float, object]:
    """(best wall s, CPU s of that run, the result) over ``repeat`` calls."""
    best, cpu, out = float("inf"), 0.0, None
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, cpu = wall, time.process_time() - c0
    return best, cpu, out


def peak_mib(fn) -> float:
    """Peak traced allocation (MiB) of one untimed call of ``fn`` above what was allocated before (numpy buffers
    included: numpy reports them to tracemalloc; GTSAM's C++ side holds a handful of 42-D vectors)."""
    import tracemalloc

    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return (peak - base) / 2**20


def gtsam_call_us(session) -> tuple[float, float]:
    """(us per factor call of a GTSAM linearisation, of an error evaluation) of the pipeline's graph at its start,
    best of three passes at an evaluated point: what a factor costs beside the vectorised evaluation it reads
    (a linearisation's share of the chunked Jacobian product included)."""
    from factors.options import CalibrationOptions
    from factors.solve.leg_factor import BatchEvaluator, build_graph
    from factors.solve.pipeline import build_problem

    problem = build_problem(session, CalibrationOptions())
    start = problem.initial_state()
    evaluator = BatchEvaluator(
        problem, problem.preconditioner(start, np.ones((session.n_samples, 6))), origin=start.theta
    )
    graph, values = build_graph(evaluator), evaluator.values(start)
    graph.linearize(values)  # the evaluation and the blocks at this point, once
    linearize = min(_timed(lambda: graph.linearize(values), 1)[0] for _ in range(3))
    error = min(_timed(lambda: graph.error(values), 1)[0] for _ in range(3))
    return 1e6 * linearize / session.n_samples, 1e6 * error / session.n_samples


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
        repeat = 5 if n <= 1000 else 2 if n <= 20000 else 1
        calibrate(c.session)  # warm caches and imports
        t_subcal, cpu_subcal, result = _timed(lambda c=c: calibrate(c.session), repeat)
        t_scipy, cpu_scipy, _ = _timed(lambda c=c: scipy_huber(c.session), repeat)
        limit = min(compute_limit(c.session) for _ in range(max(repeat, 2)))
        linearize_us, error_us = gtsam_call_us(c.session)
        rows.append(
            {
                "samples": n,
                "subcal_robust_s": t_subcal,
                "subcal_cpu_s": cpu_subcal,
                "scipy_huber_s": t_scipy,
                "scipy_cpu_s": cpu_scipy,
                "limit_s": limit,
                "ratio": t_subcal / t_scipy,
                "over_limit": t_subcal / limit,
                "subcal_ms_per_sample": 1e3 * t_subcal / n,
                "subcal_stages_s": result.timings_s,
                "lm_iterations": result.stage_iterations.get("lm"),
                "gtsam_linearize_us": linearize_us,
                "gtsam_error_us": error_us,
                "subcal_peak_mib": peak_mib(lambda c=c: calibrate(c.session)),
                "scipy_peak_mib": peak_mib(lambda c=c: scipy_huber(c.session)),
            }
        )
        progress.step()
    progress.close()
    e2e_n = 5000 if 5000 in counts else max(counts)  # the end-to-end target is at 5,000 samples
    e2e = end_to_end(e2e_n, repeat=3 if e2e_n >= 1000 else 1)
    return {"machine": machine(), "rows": rows, "end_to_end": e2e}


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.0f} ms" if seconds >= 0.1 else f"{seconds * 1e3:.1f} ms"


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        "## Calibration speed (`subcal bench speed`)",
        "",
        f"Machine: {r['machine']}; BLAS single-threaded; best of 1-5 runs in one sitting, same data for all three.",
        "subcal robust = the whole pipeline: Huber and Tukey IRLS (numpy kernel), GTSAM LM for every solve of the",
        "kept set (the learned noise's rounds and the last), the covariance from its final linearisation, the",
        "accuracy block; scipy =",
        '`least_squares(loss="huber")` on whitened pose residuals with the analytic Jacobian (no covariance); limit =',
        f"{LIMIT_ITERATIONS} vectorised Gauss-Newton iterations from the nominal (what any estimator of this model",
        "spends at least). Wall time, CPU time in brackets; peak = the largest traced allocation of one call (numpy",
        "buffers included); GTSAM call = us per factor call of a linearisation / of an error evaluation.",
        "",
        "| samples | subcal robust | scipy Huber | limit | subcal / scipy | subcal / limit | share: build / robust / "
        "LM / covariance / accuracy | LM iterations | GTSAM call | peak subcal / scipy |",
        "|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    stages = ("build", "robust_weights", "lm", "covariance", "accuracy")
    for row in r["rows"]:
        st = row["subcal_stages_s"]
        total = sum(st.get(k, 0.0) for k in stages) or 1.0
        share = " / ".join(f"{100 * st.get(k, 0.0) / total:.0f} %" for k in stages)
        lines.append(
            f"| {row['samples']:,} | {_ms(row['subcal_robust_s'])} ({_ms(row['subcal_cpu_s'])}) "
            f"| {_ms(row['scipy_huber_s'])} ({_ms(row['scipy_cpu_s'])}) | {_ms(row['limit_s'])} "
            f"| {row['ratio']:.2f} | {row['over_limit']:.1f} | {share} | {row['lm_iterations']} "
            f"| {row['gtsam_linearize_us']:.1f} / {row['gtsam_error_us']:.1f} us "
            f"| {row['subcal_peak_mib']:.0f} / {row['scipy_peak_mib']:.0f} MiB |"
        )
    e = r["end_to_end"]
    lines += [
        "",
        f"End to end as a user runs it, {e['samples']:,} samples (best of 3 process runs): `subcal calibrate` "
        f"{e['subcal_cli_s']:.2f} s, the scipy script {e['scipy_script_s']:.2f} s, ratio {e['ratio']:.2f}.",
        "",
        "Targets: 50 samples <= 50 ms including covariance; 5,000 samples end to end in at most half of the scipy "
        "script's time (ratio <= 0.5); 5,000 and 100,000 samples within 3x the limit, 100,000 under 1 GiB; a GTSAM "
        "factor call under 10 us (issue 32).",
    ]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(QUICK_COUNTS if args.quick else SAMPLE_COUNTS)
    return emit(args, "speed", r, markdown(r))
