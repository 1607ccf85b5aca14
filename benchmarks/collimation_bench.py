"""``subcal bench collimation``: the collimation fit against a known truth, beside plain least squares.

Scenarios (``--trials`` seeded trials each, 120 rows of five axes over 30 nights, :mod:`factors.collimation.simulate`):
``clean``; ``bad 2 %`` (bad wavefront solutions spoiling every axis by 8-20 sigma); ``bad 5 %``; ``confounded``
(the temperature tracks time over the season and the truth has a drift in time too, 2 % bad); ``2-el flexure on
z`` (a 0.3 mm flexure in sin/cos of twice the elevation, outside the default terms, 2 % bad). Fits: subcal with
the default terms (``1, sin_el, cos_el, T``), subcal ``--terms auto``, and ordinary least squares with the
default terms on every row (its covariance ``s^2 (X^T X)^-1``, its prediction 1-sigma with its own ``s``: what a
careful script without outlier handling gives). Figures: bad rows found (recall) and clean rows set aside (false
alarms); coefficient error over its standard error (z, mean and standard deviation; default terms, where the truth
has the same terms); predicted against actual error on 200 new solutions per trial (the ratio of RMS actual error
to predicted 1-sigma, median over axes and trials, and the share of axis-trials within 0.8-1.25); the z axis's
held-out RMS error; how often the confounding warning fires; how often the model is called inadequate and how
often auto chose a double-angle term on z.
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.common import Progress, emit, machine

SCENARIOS = {
    "clean": {"bad_share": 0.0},
    "bad 2 %": {"bad_share": 0.02},
    "bad 5 %": {"bad_share": 0.05},
    "confounded": {"bad_share": 0.02, "confounded": True},
    "2-el flexure on z": {"bad_share": 0.02, "double_angle_mm": 0.3},
}
DEFAULT = ("1", "sin_el", "cos_el", "T")
ROWS, NEW = 120, 200


class LeastSquares:
    """Ordinary least squares on every row, per axis, with the default terms (the baseline)."""

    def __init__(self, data):
        from factors.collimation.model import DAY_S, basis

        days = (data.time_s - data.time_s.min()) / DAY_S
        X = basis(DEFAULT, data.elevation_deg, data.temperature_c, days)
        self.fits = {}
        for axis, y in data.values.items():
            XtX_inv = np.linalg.inv(X.T @ X)
            beta = XtX_inv @ X.T @ y
            s2 = np.sum((y - X @ beta) ** 2) / (X.shape[0] - X.shape[1])
            self.fits[axis] = (beta, s2 * XtX_inv, np.sqrt(s2))

    def predict(self, el, T):
        from factors.collimation.model import basis

        X = basis(DEFAULT, el, T)
        out = {}
        for axis, (beta, cov, s) in self.fits.items():
            out[axis] = {"value": X @ beta, "sigma": np.sqrt(np.einsum("mp,pq,mq->m", X, cov, X) + s**2)}
        return out


def _trial(seed: int, scenario: dict) -> dict:
    from factors.collimation.fit import fit_collimation
    from factors.collimation.simulate import simulate_collimation

    sim = simulate_collimation(ROWS, seed=seed, **scenario)
    same_truth = {k: v for k, v in scenario.items() if k != "bad_share"}
    new = simulate_collimation(NEW, seed=10_000 + seed, bad_share=0.0, **same_truth)
    out = {}
    for name, fit in (
        ("subcal", lambda: fit_collimation(sim.data, DEFAULT)),
        ("subcal auto", lambda: fit_collimation(sim.data, "auto")),
        ("least squares", lambda: LeastSquares(sim.data)),
    ):
        model = fit()
        row: dict = {}
        if name == "least squares":
            predicted = model.predict(new.data.elevation_deg, new.data.temperature_c)
            coefficients = {a: (f[0], np.sqrt(np.diag(f[1]))) for a, f in model.fits.items()}
        else:
            predicted, _ = model.predict(new.data.elevation_deg, new.data.temperature_c, new.data.time_s)
            flagged = np.zeros(ROWS, dtype=bool)
            flagged[model.outliers] = True
            row |= {"found": int((flagged & sim.bad).sum()), "false": int((flagged & ~sim.bad).sum())}
            row["confounded"] = bool(model.confounded)
            row["inadequate"] = not model.model_adequate
            row["double_angle"] = any(t.endswith("2el") for t in model.axes["z_mm"].terms)
            coefficients = {a: (f.coefficients, np.sqrt(np.diag(f.covariance))) for a, f in model.axes.items()}
        if name != "subcal auto":
            row["z"] = [
                float((b[k] - sim.truth[a][t]) / se[k])
                for a, (b, se) in coefficients.items()
                for k, t in enumerate(DEFAULT)
            ]
        row["ratio"] = [
            float(np.sqrt(np.mean(((new.data.values[a] - p["value"]) / p["sigma"]) ** 2))) for a, p in predicted.items()
        ]
        row["z_rms_mm"] = float(np.sqrt(np.mean((new.data.values["z_mm"] - predicted["z_mm"]["value"]) ** 2)))
        out[name] = row
    out["n_bad"] = int(sim.bad.sum())
    return out


def run(trials: int) -> dict:
    """Every scenario's trials and their summary."""
    progress = Progress(trials * len(SCENARIOS), "collimation")
    out = {"machine": machine(), "trials": trials, "rows": ROWS, "scenarios": {}}
    for name, scenario in SCENARIOS.items():
        runs = []
        for seed in range(trials):
            runs.append(_trial(seed, scenario))
            progress.step()
        out["scenarios"][name] = _summary(runs)
    progress.close()
    return out


def _summary(runs: list[dict]) -> dict:
    bad = sum(r["n_bad"] for r in runs)
    clean = len(runs) * ROWS - bad
    summary = {}
    for fit in ("subcal", "subcal auto", "least squares"):
        rows = [r[fit] for r in runs]
        ratios = np.array([x for r in rows for x in r["ratio"]])
        s = {
            "ratio_median": float(np.median(ratios)),
            "ratio_in_band": float(np.mean((ratios >= 0.8) & (ratios <= 1.25))),
            "z_rms_mm": float(np.mean([r["z_rms_mm"] for r in rows])),
        }
        if "z" in rows[0]:
            z = np.array([x for r in rows for x in r["z"]])
            s |= {"z_mean": float(z.mean()), "z_std": float(z.std())}
        if "found" in rows[0]:
            s |= {
                "recall": float(sum(r["found"] for r in rows) / bad) if bad else None,
                "false_alarm_rate": float(sum(r["false"] for r in rows) / clean),
                "confounding_warned": float(np.mean([r["confounded"] for r in rows])),
                "inadequate": float(np.mean([r["inadequate"] for r in rows])),
                "double_angle_chosen": float(np.mean([r["double_angle"] for r in rows])),
            }
        summary[fit] = s
    return summary


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        f"{r['trials']} seeded trials per scenario, {r['rows']} rows of five axes over 30 nights, 200 new solutions "
        f"per trial to judge the prediction; {r['machine']}.",
        "",
        "| scenario | fit | bad rows found | clean rows set aside | coefficient z mean / sd | actual / predicted "
        "error (median; share in 0.8-1.25) | z held-out RMS mm | confounding warned | called inadequate | "
        "2-el term on z |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, fits in r["scenarios"].items():
        for fit, s in fits.items():
            recall = "-" if s.get("recall") is None else f"{100 * s['recall']:.0f} %"
            false = "-" if "false_alarm_rate" not in s else f"{100 * s['false_alarm_rate']:.2f} %"
            z = "-" if "z_mean" not in s else f"{s['z_mean']:+.2f} / {s['z_std']:.2f}"
            warned = "-" if "confounding_warned" not in s else f"{100 * s['confounding_warned']:.0f} %"
            inadequate = "-" if "inadequate" not in s else f"{100 * s['inadequate']:.0f} %"
            double = "-" if fit != "subcal auto" else f"{100 * s['double_angle_chosen']:.0f} %"
            lines.append(
                f"| {name} | {fit} | {recall} | {false} | {z} | {s['ratio_median']:.2f}; "
                f"{100 * s['ratio_in_band']:.0f} % | {s['z_rms_mm']:.4f} | {warned} | {inadequate} | {double} |"
            )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the BENCHMARKS.md section when asked."""
    r = run(2 if args.quick else args.trials)
    return emit(args, "collimation", r, markdown(r))
