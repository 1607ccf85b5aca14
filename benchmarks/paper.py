"""``subcal bench paper``: the paper's Tables 3 and 4 (and 5/6 simulated), side by side.

Every cell runs the same paired trials (same seed, so the same true parameters,
pose draws and standard-normal noise draws, scaled per cell) through every
method, plus the Cramer-Rao bound of the trial's design. Trials run in a
process pool (or on a Dask cluster with ``--scheduler``); every trial is fully
determined by its seed, so parallel and serial runs give identical numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.baselines import paper_lm, scipy_huber
from benchmarks.common import Progress, machine, update_markdown_section
from factors.options import CalibrationOptions, PriorSigmas
from factors.solve.pipeline import calibrate
from kinematics.bound import bayesian_covariance, expected_validation_errors, fisher_information
from kinematics.geometry import PRESETS, Workspace
from kinematics.metrics import commanded_pose_errors
from kinematics.session import Noise
from kinematics.simulate import latin_hypercube_poses, noise_for_level, simulate_campaign

METHODS = (
    "nominal",
    "traditional LM",
    "paper robust LM",
    "scipy Huber",
    "subcal robust",
    "subcal huber-6d",
    "subcal least-squares",
    "subcal tolerance prior",
)
BOUND = "Cramer-Rao bound"
# The Bayesian bound with the prior each estimator uses: subcal's default 10 mm, and the true tolerance.
BAYES_DEFAULT = "Bayesian bound (10 mm prior)"
BAYES_TOLERANCE = "Bayesian bound (tolerance prior)"
BOUNDS = (BOUND, BAYES_DEFAULT, BAYES_TOLERANCE)
TOLERANCE_SIGMA_MM = 2.0 / np.sqrt(12.0)  # the truth's U(-1, 1) mm, as a 1-sigma prior

# The paper's Tables 3 and 4 (mean, std) for (traditional LM, robust LM): position mm, orientation deg.
PAPER_TABLE = {
    ("table3", 1.0, "mid"): {"traditional LM": (0.1062, 0.0475, 0.0139, 0.0061), "paper robust LM": (0.0329, 0.0164, 0.0034, 0.0017)},
    ("table3", 0.5, "mid"): {"traditional LM": (0.1833, 0.0799, 0.0234, 0.0114), "paper robust LM": (0.0596, 0.0298, 0.0059, 0.0028)},
    ("table3", 0.2, "mid"): {"traditional LM": (0.3634, 0.1635, 0.0361, 0.0194), "paper robust LM": (0.1276, 0.0596, 0.0122, 0.0056)},
    ("table3", 0.1, "mid"): {"traditional LM": (0.4627, 0.1830, 0.0413, 0.0217), "paper robust LM": (0.1905, 0.0945, 0.0194, 0.0099)},
    ("table4", 1.0, "low"): {"traditional LM": (0.1253, 0.0697, 0.0126, 0.0054), "paper robust LM": (0.0078, 0.0034, 0.0008, 0.0004)},
    ("table4", 1.0, "mid"): {"traditional LM": (0.3835, 0.1389, 0.0273, 0.0079), "paper robust LM": (0.0973, 0.0369, 0.0076, 0.0028)},
    ("table4", 1.0, "high"): {"traditional LM": (0.3985, 0.1708, 0.0279, 0.0123), "paper robust LM": (0.1513, 0.0722, 0.0106, 0.0053)},
}  # fmt: skip
# Tables 5 and 6: the measured experiment (mean, std, max).
PAPER_EXPERIMENT = {
    "nominal": (1.4626, 0.1875, 1.8804, 0.2444, 0.0295, 0.2847),
    "paper robust LM": (0.1182, 0.0608, 0.2690, 0.0121, 0.0072, 0.0293),
    "traditional LM": (0.2327, 0.1027, 0.5024, 0.0295, 0.0165, 0.0747),
}
TOLERANCE_OPTIONS = CalibrationOptions(
    priors=PriorSigmas(
        platform_joints_mm=TOLERANCE_SIGMA_MM, base_joints_mm=TOLERANCE_SIGMA_MM, length_offsets_mm=TOLERANCE_SIGMA_MM
    )
)
EXPERIMENT_WORKSPACE = Workspace((30.0, 30.0, 30.0), (4.0, 4.0, 4.0))
EXPERIMENT_NOISE = Noise(position_mm=0.05, orientation_deg=0.001)


@dataclass(frozen=True)
class Cell:
    """One benchmark cell: which table, workspace scale, noise level, "+-" reading."""

    table: str
    scale: float
    level: str
    reading: int

    @property
    def key(self) -> str:
        return f"{self.table}|scale={self.scale:g}|{self.level}|pm={self.reading}sigma"


def cells(quick: bool = False) -> list[Cell]:
    """All cells of the benchmark (or one for ``--quick``)."""
    if quick:
        return [Cell("table3", 1.0, "mid", 3)]
    out = [Cell("table3", s, "mid", r) for r in (3, 1) for s in (1.0, 0.5, 0.2, 0.1)]
    out += [Cell("table4", 1.0, lvl, r) for r in (3, 1) for lvl in ("low", "high")]
    out.append(Cell("experiment", 1.0, "experiment", 0))
    return out


def _errors(model, truth, targets) -> dict[str, Any]:
    pos, ang = commanded_pose_errors(model, truth, targets)
    return {"position_mm": pos.tolist(), "orientation_deg": np.rad2deg(ang).tolist()}


def run_trial(cell: Cell, trial: int) -> dict[str, Any]:
    """Every method on one seeded trial of ``cell``; returns per-pose errors and times."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        preset = PRESETS["paper"]
        seed = 1 + trial
        if cell.table == "experiment":
            workspace, noise = EXPERIMENT_WORKSPACE, EXPERIMENT_NOISE
        else:
            workspace, noise = preset.workspace, noise_for_level(cell.level, cell.reading)
        c = simulate_campaign(preset.geometry, workspace, noise, scale=cell.scale, seed=seed)
        full = latin_hypercube_poses(
            workspace, preset.geometry.home_pose, 30, 1.0, np.random.default_rng(10_000 + seed)
        )
        runs = {
            "nominal": lambda s: preset.geometry,
            "traditional LM": lambda s: paper_lm(s, robust=False),
            "paper robust LM": lambda s: paper_lm(s, robust=True),
            "scipy Huber": scipy_huber,
            "subcal robust": lambda s: calibrate(s, CalibrationOptions(method="robust")),
            "subcal huber-6d": lambda s: calibrate(s, CalibrationOptions(method="huber")),
            "subcal least-squares": lambda s: calibrate(s, CalibrationOptions(method="least-squares")),
            "subcal tolerance prior": lambda s: calibrate(s, TOLERANCE_OPTIONS),
        }
        out: dict[str, Any] = {"trial": trial, "seed": seed, "methods": {}}
        for name, fn in runs.items():
            t0 = time.perf_counter()
            try:
                result = fn(c.session)
                seconds = time.perf_counter() - t0
                model = result if name == "nominal" else result.model
                failed = False if name == "nominal" else not result.converged
            except Exception as exc:  # a baseline that crashes is a failure, not a crash of the bench
                out["methods"][name] = {"failed": True, "error": f"{type(exc).__name__}: {exc}"}
                continue
            out["methods"][name] = {
                "seconds": seconds,
                "failed": failed,
                "validation": _errors(model, c.truth, c.validation_poses),
                "extrapolation": _errors(model, c.truth, full),
            }
        F = fisher_information(c.truth, c.calibration_poses, c.session.noise)
        covariances = {
            BOUND: np.linalg.inv(F),
            BAYES_DEFAULT: bayesian_covariance(c.truth, c.calibration_poses, c.session.noise, 10.0),
            BAYES_TOLERANCE: bayesian_covariance(c.truth, c.calibration_poses, c.session.noise, TOLERANCE_SIGMA_MM),
        }
        out["bounds"] = {}
        for name, cov in covariances.items():
            bp, ba = expected_validation_errors(c.truth, c.validation_poses, cov, n_draws=2000, seed=seed)
            ep, ea = expected_validation_errors(c.truth, full, cov, n_draws=2000, seed=seed)
            out["bounds"][name] = {
                "validation": {"position_mm": bp.tolist(), "orientation_deg": np.rad2deg(ba).tolist()},
                "extrapolation": {"position_mm": ep.tolist(), "orientation_deg": np.rad2deg(ea).tolist()},
            }
        return out


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std()), "max": float(a.max())}


def summarize_cell(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean/std/max over all (trial, pose) errors per method, times and failures."""
    summary: dict[str, Any] = {}
    for name in METHODS:
        ok = [t["methods"][name] for t in trials if "validation" in t["methods"].get(name, {})]
        entry: dict[str, Any] = {
            "failures": sum(1 for t in trials if t["methods"].get(name, {}).get("failed", True)),
            "trials": len(trials),
        }
        if ok:
            for case in ("validation", "extrapolation"):
                entry[case] = {
                    q: _stats([v for m in ok for v in m[case][q]]) for q in ("position_mm", "orientation_deg")
                }
            entry["mean_seconds"] = float(np.mean([m["seconds"] for m in ok]))
        summary[name] = entry
    for bound in BOUNDS:
        summary[bound] = {
            case: {
                q: {"mean": float(np.mean([v for t in trials for v in t["bounds"][bound][case][q]]))}
                for q in ("position_mm", "orientation_deg")
            }
            for case in ("validation", "extrapolation")
        }
    return summary


def run(n_trials: int, quick: bool = False, workers: int | None = None, scheduler: str | None = None) -> dict:
    """All cells x trials; parallel over a process pool or a Dask cluster."""
    tasks = [(cell, k) for cell in cells(quick) for k in range(n_trials)]
    progress = Progress(len(tasks), "bench paper")
    results: list[dict[str, Any]] = []
    if scheduler:
        try:
            from dask.distributed import Client, as_completed
        except ImportError as exc:
            raise SystemExit("subcal: --scheduler needs dask[distributed]: pip install 'dask[distributed]'") from exc
        with Client(scheduler) as client:
            futures = [client.submit(run_trial, cell, k, pure=False) for cell, k in tasks]
            for _ in as_completed(futures):
                progress.step()
            results = [f.result() for f in futures]
    else:
        workers = workers or os.cpu_count() or 1
        if workers == 1:
            for cell, k in tasks:
                results.append(run_trial(cell, k))
                progress.step()
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = [pool.submit(run_trial, cell, k) for cell, k in tasks]
                for fut in futures:
                    results.append(fut.result())
                    progress.step()
    progress.close()
    by_cell: dict[str, Any] = {}
    for (cell, _), trial in zip(tasks, results, strict=True):
        by_cell.setdefault(cell.key, {"cell": cell.__dict__, "trials": []})["trials"].append(trial)
    for entry in by_cell.values():
        entry["summary"] = summarize_cell(entry["trials"])
        cell = Cell(**entry["cell"])
        paper = PAPER_TABLE.get((cell.table, cell.scale, cell.level)) or PAPER_TABLE.get(
            ("table3", cell.scale, cell.level)
        )
        if cell.table == "experiment":
            paper = {k: {"position_mm": v[:3], "orientation_deg": v[3:]} for k, v in PAPER_EXPERIMENT.items()}
        entry["paper"] = paper
    return {"machine": machine(), "trials_per_cell": n_trials, "cells": by_cell}


def _fmt(x: float) -> str:
    return f"{x:.4f}" if x >= 1e-3 else f"{x:.2e}"


def markdown(r: dict, command: str) -> str:
    """The BENCHMARKS.md section: one table per cell, plus the ratios that matter."""
    lines = [
        "## Paper Tables 3-6 (`subcal bench paper`)",
        "",
        f"Command: `{command}`; machine: {r['machine']}; {r['trials_per_cell']} paired trials per cell",
        "(same seeds in every cell and for every method). Errors are over all validation poses of all trials:",
        "mean, std and max; `pm=3sigma` reads the paper's +- as 3 sigma, `pm=1sigma` as 1 sigma.",
        "",
    ]
    for key, entry in r["cells"].items():
        s, paper = entry["summary"], entry["paper"] or {}
        lines += [f"### {key}", ""]
        if entry["cell"]["table"] == "experiment":
            lines.append(
                "Simulation of the paper's experiment setting (+-30 mm, +-4 deg, 0.05 mm and 0.001 deg "
                "1-sigma noise, 5 % impulses). Paper (measured): before 1.4626 mm / 0.2444 deg, "
                "robust LM 0.1182 mm / 0.0121 deg, traditional LM 0.2327 mm / 0.0295 deg."
            )
            lines.append("")
        lines += [
            "| method | pos mean (mm) | pos std | pos max | ori mean (deg) | ori std | ori max | "
            "extrap. pos mean | extrap. ori mean | time (ms) | failures | paper pos / ori mean |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for name in METHODS:
            m = s[name]
            if "validation" not in m:
                lines.append(f"| {name} | - | - | - | - | - | - | - | - | - | {m['failures']} | |")
                continue
            v, e = m["validation"], m["extrapolation"]
            ref = ""
            if name in paper and entry["cell"]["table"] != "experiment":
                p = paper[name]
                ref = f"{p[0]:.4f} / {p[2]:.4f}"
            elif name in paper:
                ref = f"{paper[name]['position_mm'][0]:.4f} / {paper[name]['orientation_deg'][0]:.4f} (measured)"
            lines.append(
                f"| {name} | {_fmt(v['position_mm']['mean'])} | {_fmt(v['position_mm']['std'])} | "
                f"{_fmt(v['position_mm']['max'])} | {_fmt(v['orientation_deg']['mean'])} | "
                f"{_fmt(v['orientation_deg']['std'])} | {_fmt(v['orientation_deg']['max'])} | "
                f"{_fmt(e['position_mm']['mean'])} | {_fmt(e['orientation_deg']['mean'])} | "
                f"{m['mean_seconds'] * 1e3:.1f} | {m['failures']} | {ref} |"
            )
        for bound in BOUNDS:
            b = s[bound]
            lines.append(
                f"| {bound} | {_fmt(b['validation']['position_mm']['mean'])} | | | "
                f"{_fmt(b['validation']['orientation_deg']['mean'])} | | | "
                f"{_fmt(b['extrapolation']['position_mm']['mean'])} | {_fmt(b['extrapolation']['orientation_deg']['mean'])} | | | |"
            )
        b = s[BOUND]
        sub = s["subcal robust"]["validation"]
        ratio_pos = sub["position_mm"]["mean"] / b["validation"]["position_mm"]["mean"]
        ratio_ori = sub["orientation_deg"]["mean"] / b["validation"]["orientation_deg"]["mean"]
        speed = s["subcal robust"]["mean_seconds"] / s["scipy Huber"]["mean_seconds"]
        extrap = s["subcal robust"]["extrapolation"]["position_mm"]["mean"]
        extrap_tol = s["subcal tolerance prior"]["extrapolation"]["position_mm"]["mean"]
        note = (
            f"subcal robust / bound: {ratio_pos:.2f} (position), {ratio_ori:.2f} (orientation); "
            f"extrapolation (calibrate in the box, validate over the full workspace) against the Bayesian bound "
            f"of the same prior: subcal robust {extrap / s[BAYES_DEFAULT]['extrapolation']['position_mm']['mean']:.2f}, "
            f"tolerance prior {extrap_tol / s[BAYES_TOLERANCE]['extrapolation']['position_mm']['mean']:.2f}; "
            f"time subcal robust / scipy Huber: {speed:.2f}"
        )
        if "paper robust LM" in paper and entry["cell"]["table"] != "experiment":
            p = paper["paper robust LM"]
            note += (
                f"; subcal robust / paper robust LM: {sub['position_mm']['mean'] / p[0]:.2f} (position), "
                f"{sub['orientation_deg']['mean'] / p[2]:.2f} (orientation)"
            )
        if entry["cell"]["table"] == "table3" and entry["cell"]["scale"] == 1.0:
            t4 = PAPER_TABLE[("table4", 1.0, "mid")]
            note += (
                f". The paper's Table 4 lists this same setting (scale 1, mid noise) with other figures: "
                f"traditional LM {t4['traditional LM'][0]} mm / {t4['traditional LM'][2]} deg, robust LM "
                f"{t4['paper robust LM'][0]} mm / {t4['paper robust LM'][2]} deg"
            )
        lines += ["", note, ""]
    return "\n".join(lines) + "\n"


def plot(r: dict, path: str) -> None:
    """Mean validation position/orientation error vs workspace scale for all methods (mid noise)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for reading, style in ((3, "-"), (1, "--")):
        cells_ = sorted(
            (e for e in r["cells"].values() if e["cell"]["table"] == "table3" and e["cell"]["reading"] == reading),
            key=lambda e: e["cell"]["scale"],
        )
        if not cells_:
            continue
        scales = [e["cell"]["scale"] for e in cells_]
        for k, name in enumerate((*METHODS[1:], BOUND)):
            for ax, q in zip(axes, ("position_mm", "orientation_deg"), strict=True):
                y = [
                    e["summary"][name]["validation"][q]["mean"] if "validation" in e["summary"][name] else np.nan
                    for e in cells_
                ]
                ax.plot(
                    scales,
                    y,
                    style,
                    marker="o",
                    ms=3,
                    color=f"C{k}",
                    label=f"{name} (pm={reading}sigma)" if q == "position_mm" else None,
                )
    for ax, unit in zip(axes, ("mean position error (mm)", "mean orientation error (deg)"), strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("workspace scale")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
    fig.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    fig.suptitle("Validation error vs workspace scale (mid noise; solid: +- = 3 sigma, dashed: 1 sigma)")
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / Markdown / plot when asked."""
    n = 2 if args.quick and args.trials == 20 else args.trials
    r = run(n, quick=args.quick, workers=args.workers, scheduler=args.scheduler)
    command = f"subcal bench paper --trials {n}" + (" --quick" if args.quick else "")
    text = markdown(r, command)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh)
    if args.markdown:
        update_markdown_section(args.markdown, "paper", text)
        if not args.quick:
            os.makedirs("docs", exist_ok=True)
            plot(r, "docs/bench_paper_scale.png")
    return 0
