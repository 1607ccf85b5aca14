"""The collimation model's HTML report: per axis, residuals against elevation and time (bad solutions marked),
the fit's curve against elevation with its 1-sigma band, and the coefficients table (Jinja2, matplotlib)."""

from __future__ import annotations

from typing import Any

import numpy as np
from jinja2 import Environment, FileSystemLoader, select_autoescape

from app.web.report import TEMPLATES
from app.web.report_figures import plt, png
from factors.collimation.data import CollimationData
from factors.collimation.model import DAY_S, CollimationModel

_env = Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(["html"]))


def collimation_report(model_doc: dict[str, Any], data_doc: dict[str, Any], title: str = "") -> str:
    """HTML text of the report of a collimation model document and the data it was fitted to."""
    model = CollimationModel.from_dict(model_doc)
    data = CollimationData.from_dict(data_doc)
    bad = np.zeros(data.n_rows, dtype=bool)
    bad[model.outliers] = True
    axes = [{"name": name, **model_doc["axes"][name]} for name in model.axes]
    figures = [_figure(model, data, axis, bad) for axis in model.axes]
    return _env.get_template("collimation.html").render(
        title=title or f"{data.n_rows} rows",
        adequate=model.model_adequate,
        reasons=model.reasons,
        warnings=model.warnings,
        n_rows=model.n_rows,
        outliers=model.outliers,
        ranges=model.ranges,
        axes=axes,
        figures=figures,
    )


def _figure(model: CollimationModel, data: CollimationData, axis: str, bad: np.ndarray) -> dict[str, str]:
    """Residuals against elevation (and time), the curve at the mean temperature with its band."""
    predicted, _ = model.predict(data.elevation_deg, data.temperature_c, data.time_s)
    residual = data.values[axis] - predicted[axis]["value"]
    unit = axis.rsplit("_", 1)[1]
    panels = 3 if data.time_s is not None else 2
    fig, ax = plt.subplots(1, panels, figsize=(4.2 * panels, 3.2))
    ax[0].plot(data.elevation_deg[~bad], residual[~bad], ".", ms=4, label="kept")
    ax[0].plot(data.elevation_deg[bad], residual[bad], "x", color="tab:red", label="set aside")
    ax[0].set(xlabel="elevation (deg)", ylabel=f"residual ({unit})", title=f"{axis}: residual vs elevation")
    ax[0].legend(fontsize=8)
    el = np.linspace(*model.ranges["elevation_deg"], 60)
    T = float(np.mean(data.temperature_c[~bad]))
    curve, _ = model.predict(
        el, np.full_like(el, T), None if data.time_s is None else np.full_like(el, data.time_s.max())
    )
    ax[1].fill_between(
        el, curve[axis]["value"] - curve[axis]["sigma"], curve[axis]["value"] + curve[axis]["sigma"], alpha=0.3
    )
    ax[1].plot(el, curve[axis]["value"], "-", label=f"fit at {T:.1f} C")
    ax[1].plot(data.elevation_deg[~bad], data.values[axis][~bad], ".", ms=3, color="0.4")
    ax[1].plot(data.elevation_deg[bad], data.values[axis][bad], "x", color="tab:red")
    ax[1].set(xlabel="elevation (deg)", ylabel=f"{axis} ({unit})", title=f"{axis}: fit +- 1 sigma")
    ax[1].legend(fontsize=8)
    if data.time_s is not None:
        days = (data.time_s - data.time_s.min()) / DAY_S
        ax[2].plot(days[~bad], residual[~bad], ".", ms=4)
        ax[2].plot(days[bad], residual[bad], "x", color="tab:red")
        ax[2].set(xlabel="days since the first row", ylabel=f"residual ({unit})", title=f"{axis}: residual vs time")
    fig.tight_layout()
    caption = f"{axis}: residuals of the kept rows (dots) and the rows set aside (red crosses); the fitted curve"
    return {"src": png(fig), "caption": caption + " against elevation at the mean temperature, with its 1-sigma band"}
