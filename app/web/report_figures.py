"""The report's figures (matplotlib, rendered to inline PNG data URLs). Units mm, deg."""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from factors.result.document import CalibrationResult
from kinematics.geometry import Geometry


def png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def figure_parameters(names: list[str], values: np.ndarray, std: np.ndarray) -> str:
    fig, ax = plt.subplots(figsize=(11, 3.2))
    mm = np.array([not n.startswith(("ds", "ta")) for n in names])
    x = np.arange(values.size)
    ax.errorbar(x[mm], values[mm], yerr=2 * std[mm], fmt="o", ms=3, capsize=2)
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set_xticks(x, names, rotation=90, fontsize=7)
    ax.set_ylabel("estimate +- 2 sigma (mm)")
    if not mm.all():  # scale errors, dimensionless: on their own axis, in ppm
        twin = ax.twinx()
        twin.errorbar(x[~mm], 1e6 * values[~mm], yerr=2e6 * std[~mm], fmt="s", ms=3, capsize=2, color="tab:orange")
        twin.set_ylabel("ds (ppm), ta (ppm/K) +- 2 sigma", color="tab:orange")
    ax.set_title("Parameter estimates")
    return png(fig)


def figure_correlation(names: list[str], cov: np.ndarray, per_leg: int) -> str:
    """Correlation matrix, one labelled block per leg (its parameters named once, along the top)."""
    s = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(s, s)
    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    im = ax.imshow(corr, cmap="RdBu_r", vmin=-1, vmax=1)
    centres = [per_leg * i + (per_leg - 1) / 2 for i in range(len(names) // per_leg)]
    legs = [f"leg {i + 1}" for i in range(len(centres))]
    ax.set_xticks(centres, legs, fontsize=10)
    ax.set_yticks(centres, legs, fontsize=10)
    for edge in range(per_leg, len(names), per_leg):
        ax.axhline(edge - 0.5, color="k", lw=0.8)
        ax.axvline(edge - 0.5, color="k", lw=0.8)
    within = ", ".join(n.rstrip("0123456789") for n in names[:per_leg])
    ax.set_xlabel(f"within each leg block, in order: {within}", fontsize=9)
    fig.colorbar(im, ax=ax, label="correlation", shrink=0.8)
    ax.set_title("Parameter correlation (by leg)")
    return png(fig)


AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def pose_residuals(result: CalibrationResult) -> tuple[np.ndarray, np.ndarray]:
    """((N, 6) residual per pose axis in mm and deg, (6,) the 1-sigma noise in the same units): the whitened
    residual is the measured pose's error over its sigma, so times the sigma it is that error (without leg noise)."""
    noise = result.noise.estimated if result.noise is not None else None
    sigma = np.ones(6) if noise is None else np.r_[[noise.position_mm] * 3, [noise.orientation_deg] * 3]
    return result.whitened_residuals * sigma, sigma


def figure_residuals(result: CalibrationResult, against: str, whitened: bool = False) -> str:
    """Residual per pose axis, mm and deg (``whitened``: over the noise sigma), rejected components in red,
    against sample index or distance from home."""
    if whitened:
        e, sigma = result.whitened_residuals, np.ones(6)
    else:
        e, sigma = pose_residuals(result)
    w = result.weights
    if against == "index":
        x, label = np.arange(e.shape[0]), "sample"
    else:
        x, label = result.distances_mm, "distance of the measured pose from home (mm)"
    fig, axes = plt.subplots(2, 3, figsize=(11, 4.6), sharex=True)
    for k, ax in enumerate(axes.ravel()):
        limit = result.options.tukey_c * sigma[k]
        # linear, a few thresholds wide: rejected components beyond it are drawn at the edge as triangles
        span = 2.5 * limit
        kept = w[:, k] > 0
        ax.scatter(x[kept], np.clip(e[kept, k], -span, span), s=4, color="tab:blue", rasterized=True)
        for sign, marker in ((1, "^"), (-1, "v")):
            far = ~kept & (sign * e[:, k] > span)
            ax.scatter(x[far], np.full(far.sum(), sign * span), s=16, marker=marker, color="tab:red")
        near = ~kept & (np.abs(e[:, k]) <= span)
        ax.scatter(x[near], e[near, k], s=8, color="tab:red", rasterized=True)
        ax.axhline(limit, color="0.6", lw=0.6, ls="--")
        ax.axhline(-limit, color="0.6", lw=0.6, ls="--")
        ax.set_ylim(-1.1 * span, 1.1 * span)
        unit = "" if whitened else (" (mm)" if k < 3 else " (deg)")
        ax.set_title(AXES[k] + unit, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes[1]:
        ax.set_xlabel(label, fontsize=8)
    kind = "whitened residual (sigmas)" if whitened else "measured minus model"
    axes[0, 0].set_ylabel(kind, fontsize=8)
    axes[1, 0].set_ylabel(kind, fontsize=8)
    fig.suptitle(
        f"Pose residuals per axis against {'pose index' if against == 'index' else 'distance from home'} "
        "(red: rejected, triangles beyond the plot; dashed: the rejection threshold)"
    )
    fig.subplots_adjust(wspace=0.3)
    return png(fig)


def figure_singular_values(sv: list[float]) -> str:
    fig, ax = plt.subplots(figsize=(5.5, 3))
    ax.semilogy(np.arange(1, len(sv) + 1), np.clip(np.asarray(sv, dtype=float), 1e-17, None), "o-", ms=3)
    ax.set_xlabel("index")
    ax.set_ylabel("relative singular value")
    ax.set_title("Identifiability (column-scaled Jacobian)")
    return png(fig)


def figure_uncertainty(model: Geometry, poses: np.ndarray, pos: np.ndarray, ang: np.ndarray) -> str:
    """Expected position (mm) and orientation (rad) error at ``poses`` (N, 6; mm, rad) against distance."""
    dist = np.linalg.norm(poses[:, :3] - model.home_pose[:3], axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
    axes[0].scatter(dist, pos, s=8)
    axes[0].set_ylabel("expected position error (mm)")
    axes[1].scatter(dist, np.rad2deg(ang), s=8, color="tab:orange")
    axes[1].set_ylabel("expected orientation error (deg)")
    for ax in axes:
        ax.set_ylim(bottom=0)
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    for ax in axes:
        ax.set_xlabel("distance of the pose from home (mm)")
    fig.suptitle("Predicted command accuracy over the workspace (from the covariance)")
    return png(fig)
