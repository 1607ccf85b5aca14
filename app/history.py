"""An actuator's calibration history: accuracy and drift per campaign, and its trend plot (inline SVG)."""

from __future__ import annotations

import html
from dataclasses import dataclass

from app.db.models import CalibrationJob


@dataclass(frozen=True)
class HistoryPoint:
    """One calibration on the actuator's timeline.

    Attributes:
        job_id: the calibration.
        accuracy_mm: held-out validation mean position error (mm) when validated, else the fit's RMS
            leg misfit over clean samples (mm); None without a result.
        validated: whether ``accuracy_mm`` is a held-out validation.
        drift_mm: predicted mean command position change over the workspace against the previous
            succeeded calibration of another session (mm), None when there is none or it is not comparable.
        drift_changed: the drift verdict (a significant command change above the practical threshold).
        drift_note: why there is no drift figure, or empty.
    """

    job_id: int
    accuracy_mm: float | None
    validated: bool
    drift_mm: float | None = None
    drift_changed: bool | None = None
    drift_note: str = ""


def history(jobs: list[CalibrationJob]) -> dict[int, HistoryPoint]:
    """Accuracy and drift of each calibration in ``jobs``, keyed by job id, from their stored summaries
    (:mod:`app.summary`; :func:`app.crud.ensure_summaries` fills those of older rows): no result is parsed."""
    points: dict[int, HistoryPoint] = {}
    for job in jobs:
        s = job.summary or {}
        if "unreadable" in s:  # a stored document this version cannot read: the row says so
            points[job.id] = HistoryPoint(job.id, None, False, drift_note=f"result unreadable: {s['unreadable']}")
            continue
        validated = s.get("validation_position_mm") is not None and not s.get("in_sample")
        accuracy = s.get("validation_position_mm") if validated else s.get("clean_leg_rms_mm")
        drift = s.get("drift") or {}
        points[job.id] = HistoryPoint(
            job.id, accuracy, validated, drift.get("position_mm"), drift.get("changed"), drift.get("note", "")
        )
    return points


def drift_text(point: HistoryPoint | None) -> str:
    """The history table's drift cell."""
    if point is None or (point.drift_mm is None and not point.drift_note):
        return "-"
    if point.drift_note:
        return point.drift_note
    return f"{'changed' if point.drift_changed else 'no change'}, command moves {point.drift_mm:.4g} mm"


def trend_svg(points: list[HistoryPoint]) -> str:
    """Inline SVG, oldest first: accuracy per calibration (top panel), drift per campaign (bottom panel).

    Each panel has its own scale from 0 (drift between campaigns can be 100x the accuracy). Empty below 2 points.
    """
    shown = [p for p in points if p.accuracy_mm is not None]
    if len(shown) < 2:
        return ""
    width, panel, pad, gap = 640, 90, 48, 28
    xs = [pad + k * (width - 2 * pad) / (len(shown) - 1) for k in range(len(shown))]
    drifts = [p.drift_mm for p in shown if p.drift_mm is not None]
    parts = [
        _panel(xs, [p.accuracy_mm for p in shown], shown, gap, panel, width, pad, "accuracy", "circle"),
        _panel(xs, [p.drift_mm for p in shown], shown, 2 * gap + panel, panel, width, pad, "drift", "rect")
        if drifts
        else "",
    ]
    height = 2 * (gap + panel) + 8 if drifts else gap + panel + 8
    return (
        f'<svg id="trend" width="{width}" height="{height}" role="img" aria-label="accuracy and drift per calibration">'
        + "".join(parts)
        + "</svg>"
    )


def _panel(xs, values, shown, top_y, panel, width, pad, kind: str, mark: str) -> str:
    present = [v for v in values if v is not None]
    top = max(present) or 1.0
    base = top_y + panel

    def y(value: float) -> float:
        return base - value / top * (panel - 10)

    if kind == "accuracy":
        title = "accuracy per calibration (mm): green held-out validation, amber leg misfit of the fit"
    else:
        title = "drift since the previous campaign: mean command change over the workspace (mm), red = changed"
    line = " ".join(f"{x:.1f},{y(v):.1f}" for x, v in zip(xs, values, strict=True) if v is not None)
    marks = []
    for x, v, p in zip(xs, values, shown, strict=True):
        if v is None:
            continue
        if kind == "accuracy":
            colour, what = ("#176117", "validation") if p.validated else ("#a67c00", "leg misfit")
            marks.append(
                f'<circle cx="{x:.1f}" cy="{y(v):.1f}" r="4" fill="{colour}">'
                f"<title>calibration {p.job_id}: {what} {v:.4g} mm</title></circle>"
            )
        else:
            colour = "#a33" if p.drift_changed else "#777"
            marks.append(
                f'<rect x="{x - 4:.1f}" y="{y(v) - 4:.1f}" width="8" height="8" fill="{colour}">'
                f"<title>calibration {p.job_id}: command moves {v:.4g} mm since the previous campaign</title></rect>"
            )
    return (
        f'<text x="{pad}" y="{top_y - 8}" font-size="11">{html.escape(title)}</text>'
        f'<line x1="{pad}" y1="{base}" x2="{width - pad}" y2="{base}" stroke="#ccc"/>'
        f'<text x="4" y="{base + 4}" font-size="10">0</text>'
        f'<text x="4" y="{base - panel + 14}" font-size="10">{top:.3g}</text>'
        f'<polyline points="{line}" fill="none" stroke="#bbb"/>{"".join(marks)}'
    )
