"""The actuator page's trend plots: inline SVG, one panel per quantity, dates on x, units on y (no JavaScript).

Panels (oldest left): the predicted command error (the accuracy block's claim, red where the model misses an
effect); the held-out command error of each validated calibration with the actuator's required
accuracy as a dashed line; the fit's misfit (RMS leg residual of the clean samples); the drift since the
previous comparable calibration (mean command change, red where it changed). Each panel has its own scale
from 0: drift between campaigns can be 100x the accuracy. The SVG scales to the page width (viewBox).
"""

from __future__ import annotations

import html
from datetime import datetime

WIDTH, PANEL, LEFT, RIGHT, TOP = 760, 120, 64, 40, 26


def _ticks(top: float) -> list[float]:
    """Three round values from 0 to about ``top``."""
    if top <= 0:
        return [0.0]
    from math import floor, log10

    step = 10 ** floor(log10(top / 2))
    for m in (1, 2, 5, 10):
        if top / (m * step) <= 3:
            step *= m
            break
    return [k * step for k in range(int(top / step) + 1)]


def _panel(
    y0: float, title: str, series: list[tuple[datetime, float, str, str]], times, line: float | None = None
) -> str:
    """One panel at height ``y0``: ``series`` of (date, value, colour, tooltip), an optional dashed line."""
    t0, t1 = min(times).timestamp(), max(times).timestamp()
    span = (t1 - t0) or 1.0

    def x(t: datetime) -> float:
        return LEFT + (t.timestamp() - t0) / span * (WIDTH - LEFT - RIGHT)

    values = [v for _, v, _, _ in series] + ([line] if line else [])
    top = max(values, default=0.0) * 1.15 or 1.0
    base = y0 + PANEL

    def y(v: float) -> float:
        return base - v / top * PANEL

    parts = [f'<text x="{LEFT}" y="{y0 - 8}" font-size="12" font-weight="600">{html.escape(title)}</text>']
    for v in _ticks(top):
        parts.append(f'<line x1="{LEFT}" y1="{y(v):.1f}" x2="{WIDTH - RIGHT}" y2="{y(v):.1f}" stroke="#eee"/>')
        parts.append(f'<text x="{LEFT - 6}" y="{y(v) + 4:.1f}" font-size="10" text-anchor="end">{v:g}</text>')
    parts.append(f'<line x1="{LEFT}" y1="{base}" x2="{WIDTH - RIGHT}" y2="{base}" stroke="#999"/>')
    if line:
        parts.append(
            f'<line x1="{LEFT}" y1="{y(line):.1f}" x2="{WIDTH - RIGHT}" y2="{y(line):.1f}" stroke="#a33" '
            f'stroke-dasharray="6 4"><title>required accuracy {line:g} mm</title></line>'
        )
    if len(series) > 1:
        path = " ".join(f"{x(t):.1f},{y(v):.1f}" for t, v, _, _ in series)
        parts.append(f'<polyline points="{path}" fill="none" stroke="#bbb"/>')
    for t, v, colour, tip in series:
        parts.append(
            f'<circle cx="{x(t):.1f}" cy="{y(v):.1f}" r="4" fill="{colour}"><title>{html.escape(tip)}</title></circle>'
        )
    return "".join(parts)


def _date_axis(y: float, times: list[datetime]) -> str:
    t0, t1 = min(times), max(times)
    labels = [t0] if t0 == t1 else [t0 + (t1 - t0) * k / 4 for k in range(5)]
    span = (t1.timestamp() - t0.timestamp()) or 1.0
    fmt = "%Y-%m-%d" if span > 3 * 86400 else "%m-%d %H:%M"  # campaigns days apart, or one day's
    parts = []
    for t in labels:
        xx = LEFT + (t.timestamp() - t0.timestamp()) / span * (WIDTH - LEFT - RIGHT)
        parts.append(f'<text x="{xx:.1f}" y="{y}" font-size="10" text-anchor="middle">{t:{fmt}}</text>')
    return "".join(parts)


def trend_svg(points: list, dates: list[datetime], required_mm: float | None = None) -> str:
    """Inline SVG of calibrations ``points`` (:class:`app.web.history.HistoryPoint`, oldest first) finished at
    ``dates``: the three panels of the module docstring; empty below two calibrations with figures."""
    rows = [(d, p) for d, p in zip(dates, points, strict=True) if p.accuracy_mm is not None]
    if len(rows) < 2:
        return ""
    times = [d for d, _ in rows]
    held = [
        (d, p.accuracy_mm, "#176117", f"calibration {p.job_id}: held-out {p.accuracy_mm:.4g} mm")
        for d, p in rows
        if p.validated
    ]
    fit = [
        (d, p.accuracy_mm, "#a67c00", f"calibration {p.job_id}: misfit {p.accuracy_mm:.4g} mm")
        for d, p in rows
        if not p.validated
    ]
    drift = [
        (
            d,
            p.drift_mm,
            "#a33" if p.drift_changed else "#777",
            f"calibration {p.job_id}: command moved {p.drift_mm:.4g} mm",
        )
        for d, p in rows
        if p.drift_mm is not None
    ]
    predicted = [
        (
            d,
            p.predicted_mm,
            "#a33" if p.adequate is False else "#1f4e8c",
            f"calibration {p.job_id}: predicted {p.predicted_mm:.4g} mm"
            + (" (the model misses an effect)" if p.adequate is False else ""),
        )
        for d, p in rows
        if p.predicted_mm is not None
    ]
    panels = [
        (
            "predicted command error (mm); red: the model misses an effect; dashed: required accuracy",
            predicted,
            required_mm if predicted else None,
        ),
        ("held-out command error of the validated calibrations (mm); dashed: required accuracy", held, required_mm),
        ("fit misfit: RMS leg residual of the clean samples (mm)", fit, None),
        ("drift since the previous comparable calibration: mean command change (mm); red: changed", drift, None),
    ]
    shown = [p for p in panels if p[1] or p[2]]  # the held-out panel stays, with its line, before validations
    height = TOP + len(shown) * (PANEL + 44) + 10
    body = "".join(
        _panel(TOP + k * (PANEL + 44), title, series, times, line)
        + _date_axis(TOP + k * (PANEL + 44) + PANEL + 14, times)
        for k, (title, series, line) in enumerate(shown)
    )
    return (
        f'<svg id="trend" viewBox="0 0 {WIDTH} {height}" width="100%" style="max-width:{WIDTH}px" role="img" '
        f'aria-label="accuracy and drift per calibration, over time" font-family="system-ui, sans-serif">{body}</svg>'
    )
