"""``subcal bench speed``: calibration time against sample count, side by side with scipy.

Same data for both (SPEC section 6 protocol, scale 1, mid noise, 3-sigma
reading); subcal robust includes the covariance, scipy ``least_squares(loss=
"huber")`` (see :mod:`benchmarks.baselines`) does not. Ratios are what count:
this machine is shared and noisy.
"""

from __future__ import annotations

import argparse

from benchmarks.baselines import scipy_huber
from benchmarks.common import Progress, best_time, emit, machine
from factors.solver import calibrate
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

SAMPLE_COUNTS = (50, 200, 1000, 2000, 5000)
QUICK_COUNTS = (50, 200)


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
    return {"machine": machine(), "rows": rows}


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
    lines += [
        "",
        "Targets: 50 samples <= 50 ms including covariance; 5,000 samples in at most half of scipy's time "
        "(ratio <= 0.5); growth linear in samples (per-sample cost flat).",
    ]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(QUICK_COUNTS if args.quick else SAMPLE_COUNTS)
    return emit(args, "speed", r, markdown(r))
