"""An actuator's calibration history: accuracy and drift per campaign, and its trend plot (inline SVG)."""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

from app.db.models import CalibrationJob
from kinematics.errors import InputError

# Drift per row costs one comparison (~40 ms); older rows show "-" so the page stays fast.
MAX_DRIFT_ROWS = 12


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


def _accuracy(result) -> tuple[float | None, bool]:
    validation = result.validation
    if validation is not None and validation.model is not None and not validation.in_sample:
        return validation.model.position_mean_mm, True
    rms = result.clean_leg_rms_mm()
    return (None if math.isnan(rms) else rms), False


def history(jobs: list[CalibrationJob]) -> dict[int, HistoryPoint]:
    """Accuracy and drift of each calibration in ``jobs`` (newest first, as listed), keyed by job id."""
    from factors.result import CalibrationResult

    results: dict[int, CalibrationResult | None] = {}
    points: dict[int, HistoryPoint] = {}
    for job in jobs:
        try:
            results[job.id] = CalibrationResult.from_dict(job.result) if job.result else None
        except InputError as exc:  # a stored document this version cannot read: the row says so
            points[job.id] = HistoryPoint(job.id, None, False, drift_note=f"result unreadable: {exc}")
    succeeded = [j for j in jobs if j.status == "succeeded" and results.get(j.id) is not None]
    for k, job in enumerate(jobs):
        if job.id in points:
            continue
        result = results[job.id]
        accuracy, validated = _accuracy(result) if result is not None else (None, False)
        point = HistoryPoint(job.id, accuracy, validated)
        if job in succeeded and k < MAX_DRIFT_ROWS:
            point = _with_drift(point, job, result, succeeded, results)
        points[job.id] = point
    return points


def _with_drift(point: HistoryPoint, job, result, succeeded, results) -> HistoryPoint:
    """The point with its drift against the previous comparable calibration of another session, if any."""
    from factors.drift import comparable, compare

    earlier = [p for p in succeeded if p.id < job.id and p.session_id != job.session_id]
    previous = next((p for p in earlier if comparable(results[p.id], result) is None), None)
    if previous is None:
        note = "no earlier comparable calibration" if earlier else ""
        if earlier:
            note += f" ({comparable(results[earlier[0].id], result)})"
        return HistoryPoint(job.id, point.accuracy_mm, point.validated, drift_note=note)
    drift = compare(results[previous.id], result)
    change = drift.command_change["position_mm"]["mean"]
    return HistoryPoint(job.id, point.accuracy_mm, point.validated, change, drift.changed)


def drift_text(point: HistoryPoint | None) -> str:
    """The history table's drift cell."""
    if point is None or (point.drift_mm is None and not point.drift_note):
        return "-"
    if point.drift_note:
        return f"not comparable: {point.drift_note}"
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
