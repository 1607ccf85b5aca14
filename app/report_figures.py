"""The report's figures (matplotlib, rendered to inline PNG data URLs). Units mm, deg."""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from factors.result import CalibrationResult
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


def figure_correlation(names: list[str], cov: np.ndarray) -> str:
    s = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(s, s)
    fig, ax = plt.subplots(figsize=(9, 8))
    im = ax.imshow(corr, cmap="RdBu_r", vmin=-1, vmax=1)
    ticks = range(len(names))  # every parameter labelled
    ax.set_xticks(ticks, names, rotation=90, fontsize=6)
    ax.set_yticks(ticks, names, fontsize=6)
    fig.colorbar(im, ax=ax, label="correlation")
    ax.set_title("Parameter correlation")
    return png(fig)


AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def figure_residuals(result: CalibrationResult, against: str) -> str:
    """Whitened residual per pose axis (rejected components in red) against sample index or distance."""
    e, w = result.whitened_residuals, result.weights
    if against == "index":
        x, label = np.arange(e.shape[0]), "sample"
    else:
        x, label = result.distances_mm, "distance of the measured pose from home (mm)"
    fig, axes = plt.subplots(2, 3, figsize=(11, 4.6), sharex=True, sharey=True)
    for k, ax in enumerate(axes.ravel()):
        kept = w[:, k] > 0
        ax.scatter(x[kept], e[kept, k], s=4, color="tab:blue", rasterized=True)
        ax.scatter(x[~kept], e[~kept, k], s=8, color="tab:red", rasterized=True)
        ax.axhline(result.options.tukey_c, color="0.6", lw=0.6, ls="--")
        ax.axhline(-result.options.tukey_c, color="0.6", lw=0.6, ls="--")
        ax.set_title(AXES[k], fontsize=9)
        ax.set_yscale("symlog", linthresh=5.0)
        ax.set_yticks([-100, -10, -3, 0, 3, 10, 100], ["-100", "-10", "-3", "0", "3", "10", "100"], fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel(label, fontsize=8)
    axes[0, 0].set_ylabel("whitened residual")
    axes[1, 0].set_ylabel("whitened residual")
    fig.suptitle(
        f"Residuals per pose axis against {'pose index' if against == 'index' else 'distance from home'} "
        "(red: rejected; dashed: the rejection threshold)"
    )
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
    axes[0].scatter(dist, pos * 1e3, s=8)
    axes[0].set_ylabel("expected position error (um)")
    axes[1].scatter(dist, np.rad2deg(ang) * 1e3, s=8, color="tab:orange")
    axes[1].set_ylabel("expected orientation error (mdeg)")
    for ax in axes:
        ax.set_xlabel("distance of the pose from home (mm)")
    fig.suptitle("Predicted command accuracy over the workspace (from the covariance)")
    return png(fig)
