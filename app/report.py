"""Self-contained HTML report of a calibration Result (figures inline as PNG).

Figures: parameter estimates with 2-sigma bars, correlation heat map,
per-sample whitened residuals with outliers marked, singular values, and the
predicted position/orientation uncertainty over the workspace. Units mm, deg.
"""

from __future__ import annotations

import base64
import html
import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from factors.result import CalibrationResult
from factors.robust import OUTLIER_NORM_6D
from kinematics.bound import expected_validation_errors
from kinematics.geometry import Geometry, workspace_for
from kinematics.simulate import latin_hypercube_poses


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _figure_parameters(names: list[str], values: np.ndarray, std: np.ndarray) -> str:
    fig, ax = plt.subplots(figsize=(11, 3.2))
    mm = np.array([not n.startswith("ds") for n in names])
    x = np.arange(values.size)
    ax.errorbar(x[mm], values[mm], yerr=2 * std[mm], fmt="o", ms=3, capsize=2)
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set_xticks(x, names, rotation=90, fontsize=7)
    ax.set_ylabel("estimate +- 2 sigma (mm)")
    if not mm.all():  # scale errors, dimensionless: on their own axis, in ppm
        twin = ax.twinx()
        twin.errorbar(x[~mm], 1e6 * values[~mm], yerr=2e6 * std[~mm], fmt="s", ms=3, capsize=2, color="tab:orange")
        twin.set_ylabel("ds +- 2 sigma (ppm)", color="tab:orange")
    ax.set_title("Parameter estimates")
    return _png(fig)


def _figure_correlation(names: list[str], cov: np.ndarray) -> str:
    s = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(s, s)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    im = ax.imshow(corr, cmap="RdBu_r", vmin=-1, vmax=1)
    step = len(names) // 6
    ticks = range(0, len(names), step)
    ax.set_xticks(ticks, [names[i] for i in ticks], rotation=90, fontsize=7)
    ax.set_yticks(ticks, [names[i] for i in ticks], fontsize=7)
    fig.colorbar(im, ax=ax, label="correlation")
    ax.set_title("Parameter correlation")
    return _png(fig)


def _figure_residuals(result: CalibrationResult) -> str:
    norms = np.linalg.norm(result.whitened_residuals, axis=1)
    outlier = result.outliers
    fig, ax = plt.subplots(figsize=(11, 3))
    idx = np.arange(norms.size)
    ax.bar(idx[~outlier], norms[~outlier], color="tab:blue", label="inlier")
    ax.bar(idx[outlier], norms[outlier], color="tab:red", label="outlier")
    ax.axhline(OUTLIER_NORM_6D, color="tab:red", ls="--", lw=0.8, label="99.9 % chi(6)")
    if np.nanmax(norms) > 20 * OUTLIER_NORM_6D:
        ax.set_yscale("log")
    ax.set_xlabel("sample")
    ax.set_ylabel("whitened residual norm")
    ax.legend(fontsize=8)
    ax.set_title("Per-sample residuals")
    return _png(fig)


def _figure_singular_values(sv: list[float]) -> str:
    fig, ax = plt.subplots(figsize=(5.5, 3))
    ax.semilogy(np.arange(1, len(sv) + 1), np.clip(np.asarray(sv, dtype=float), 1e-17, None), "o-", ms=3)
    ax.set_xlabel("index")
    ax.set_ylabel("relative singular value")
    ax.set_title("Identifiability (column-scaled Jacobian)")
    return _png(fig)


def _figure_uncertainty(model: Geometry, cov: np.ndarray) -> str:
    ws = workspace_for(model)
    poses = latin_hypercube_poses(ws, model.home_pose, 300, 1.0, np.random.default_rng(0))
    pos, ang = expected_validation_errors(model, poses, cov, n_draws=1000)
    dist = np.linalg.norm(poses[:, :3] - model.home_pose[:3], axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
    axes[0].scatter(dist, pos * 1e3, s=8)
    axes[0].set_ylabel("expected position error (um)")
    axes[1].scatter(dist, np.rad2deg(ang) * 1e3, s=8, color="tab:orange")
    axes[1].set_ylabel("expected orientation error (mdeg)")
    for ax in axes:
        ax.set_xlabel("distance of the pose from home (mm)")
    fig.suptitle("Predicted command accuracy over the workspace (from the covariance)")
    return _png(fig)


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return html.escape(str(value))


def _drift_section(result: CalibrationResult, previous: CalibrationResult | None) -> str:
    if previous is None:
        return ""
    from factors.drift import compare

    d = compare(previous, result).to_dict()
    verdict = "changed" if d["changed"] else "no significant change"
    rows = "".join(
        f"<tr><td>{html.escape(p['name'])}</td><td>{p['difference']:+.4f}</td><td>{p['std']:.4f}</td>"
        f"<td>{p['z']:+.2f}</td></tr>"
        for p in sorted(d["parameters"], key=lambda p: -abs(p["z"]))[:10]
    )
    return (
        f"<h2>Drift since the previous calibration</h2><p><b>{verdict}</b>: Mahalanobis distance "
        f"{d['mahalanobis']:.2f} over {d['dof']} dof (p = {d['p_value']:.3g}); parameters beyond |z| = "
        f"{d['z_threshold']:.2f}: {html.escape(', '.join(d['significant']) or 'none')}.</p>"
        "<table><tr><th>parameter</th><th>change (mm)</th><th>std (mm)</th><th>z</th></tr>" + rows + "</table>"
    )


def _verdict(result: CalibrationResult) -> str:
    """The usable / not usable banner at the top of the report."""
    if result.usable:
        return '<p class="ok"><b>Usable</b>: the quality gate passed.</p>'
    reasons = "".join(f"<li>{html.escape(r)}</li>" for r in result.quality.reasons)
    banner = "<p><b>NOT USABLE</b>: do not command the actuator with this model.</p>"
    return f'<div class="warn" id="verdict">{banner}<ul>{reasons}</ul></div>'


def _figure_list(result: CalibrationResult) -> list[tuple[str, str]]:
    """(title, data URL) of the report's figures."""
    names, cov, ident = list(result.names), result.covariance, result.identifiability
    figures = [
        ("Parameters", _figure_parameters(names, result.theta, result.std)),
        ("Residuals", _figure_residuals(result)),
    ]
    if np.all(np.isfinite(cov)):
        figures.append(("Correlation", _figure_correlation(names, cov)))
        if result.layout.n_params == result.layout.n_kinematic:  # the pose sensitivity is the kinematic model's
            figures.append(("Predicted uncertainty", _figure_uncertainty(result.model, cov)))
    if ident.get("singular_values"):
        figures.append(("Singular values", _figure_singular_values(ident["singular_values"])))
    return figures


def _summary_rows(result: CalibrationResult) -> list[tuple[str, Any]]:
    """(label, value) rows of the summary table."""
    ident = result.identifiability
    rows = [
        ("method", result.options.method),
        ("converged", result.converged),
        ("LM iterations", result.iterations),
        ("final error", result.final_error),
        ("variance factor", result.variance_factor),
        ("samples", result.weights.shape[0]),
        ("outlier samples", int(result.outliers.sum())),
        ("rank", ident.get("rank")),
        ("condition number", ident.get("condition_number")),
    ]
    reg = result.registration.to_dict() if result.registration else None
    if reg:
        rows += [
            ("base_T_tracker (mm, deg)", " ".join(f"{v:.4f}" for v in reg["base_T_tracker"])),
            ("platform_T_target (mm, deg)", " ".join(f"{v:.4f}" for v in reg["platform_T_target"])),
            ("gauge", reg["gauge"]),
        ]
    val = result.validation
    if val is not None and val.model is not None:
        rows += [
            (
                f"validation position mean / max (mm, {val.basis})",
                f"{_fmt(val.model.position_mean_mm)} / {_fmt(val.model.position_max_mm)}",
            ),
            (
                f"validation orientation mean / max (deg, {val.basis})",
                f"{_fmt(val.model.orientation_mean_deg)} / {_fmt(val.model.orientation_max_deg)}",
            ),
        ]
        if val.nominal is not None:
            rows.append(("nominal model position mean (mm)", _fmt(val.nominal.position_mean_mm)))
    return rows


def render_report(result: CalibrationResult, previous: CalibrationResult | None = None) -> str:
    """HTML text of the report of a result, with a drift section against ``previous``
    (an earlier result of the same actuator) when given."""
    names = list(result.names)
    values, std, ident = result.theta, result.std, result.identifiability
    figures = _figure_list(result)
    rows = _summary_rows(result)
    summary = "".join(f"<tr><th>{html.escape(k)}</th><td>{_fmt(v)}</td></tr>" for k, v in rows)
    warnings = "".join(f"<li>{html.escape(w)}</li>" for w in result.warnings)
    corr = "".join(
        f"<li>{html.escape(c['a'])} / {html.escape(c['b'])}: r = {c['r']:+.3f}</li>"
        for c in result.correlation_warnings()
    )
    params = "".join(
        f"<tr><td>{html.escape(n)}</td><td>{_fmt(float(v))}</td><td>{_fmt(float(sd))}</td></tr>"
        for n, v, sd in zip(names, values, std, strict=True)
    )
    weak = "".join(
        "<li>"
        + html.escape(" ".join(f"{t['coefficient']:+.2f} {t['name']}" for t in d["combination"]))
        + f" (relative singular value {d['singular_value']:.2e}"
        + (f"; set by the {d['prior']['group']} prior" if d.get("prior") else "")
        + ")</li>"
        for d in ident.get("weak_directions", [])
    )
    figs = "".join(f'<h2>{html.escape(t)}</h2><img alt="{html.escape(t)}" src="{src}">' for t, src in figures)
    version = result.software_version
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>subcal calibration report</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; max-width: 1100px; color: #222; }}
table {{ border-collapse: collapse; margin-bottom: 1em; }}
th, td {{ border: 1px solid #ccc; padding: 3px 8px; text-align: left; font-size: 14px; }}
img {{ max-width: 100%; }}
.warn {{ color: #a33; }} .ok {{ color: #176117; }}
</style></head><body>
<h1>Calibration report</h1>
{_verdict(result)}
<p>subcal {html.escape(str(version))}: {result.n_params} parameters (mm), angles in degrees.</p>
<table>{summary}</table>
<h2>Warnings</h2><ul class="warn">{warnings or "<li>none</li>"}</ul>
<h2>Strong correlations (|r| &gt; 0.9)</h2><ul>{corr or "<li>none</li>"}</ul>
<h2>Weakest parameter combinations</h2><ul>{weak or "<li>none</li>"}</ul>
{_drift_section(result, previous)}
{figs}
<h2>Parameter table</h2><table><tr><th>name</th><th>value (mm)</th><th>std (mm)</th></tr>{params}</table>
</body></html>
"""
