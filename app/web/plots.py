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
NARROW = 380  # the phone's version: drawn at about the size it is shown, so 10-12 px text stays 10-12 px
TITLE_LINE, CHAR_PX = 15, 7.6  # a title line's height; the width of a bold 12 px character at most (measured: 7.3)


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


def title_lines(title: str, width: float, left: float = LEFT) -> list[str]:
    """A chart title as lines that fit ``width - left`` px at 12 px: whole when it fits, else broken at ``"; "``
    (then at spaces)."""
    room = max(20, int((width - left) / CHAR_PX))
    if len(title) <= room:
        return [title]
    lines: list[str] = []
    for part in title.split("; "):
        words, line = part.split(" "), ""
        for word in words:
            if line and len(line) + 1 + len(word) > room:
                lines.append(line)
                line = word
            else:
                line = f"{line} {word}" if line else word
        lines.append(line)
    return lines


def title_svg(title: str, x: float, y_last: float, width: float) -> str:
    """SVG text of ``title`` wrapped to ``width`` (:func:`title_lines`), its last line at ``y_last``."""
    lines = title_lines(title, width, x)
    first = y_last - (len(lines) - 1) * TITLE_LINE
    spans = "".join(
        f'<tspan x="{x}" dy="{0 if k == 0 else TITLE_LINE}">{html.escape(line)}</tspan>' for k, line in enumerate(lines)
    )
    return f'<text x="{x}" y="{first}" font-size="12" font-weight="600">{spans}</text>'


def _panel(
    y0: float,
    title: str,
    series: list[tuple[datetime, float, str, str]],
    times,
    line: float | None = None,
    width: float = WIDTH,
) -> str:
    """One panel at height ``y0`` (its title above): ``series`` of (date, value, colour, tooltip), an optional
    dashed line, ``width`` px wide."""
    t0, t1 = min(times).timestamp(), max(times).timestamp()
    span = (t1 - t0) or 1.0

    def x(t: datetime) -> float:
        return LEFT + (t.timestamp() - t0) / span * (width - LEFT - RIGHT)

    values = [v for _, v, _, _ in series] + ([line] if line else [])
    top = max(values, default=0.0) * 1.15 or 1.0
    base = y0 + PANEL

    def y(v: float) -> float:
        return base - v / top * PANEL

    parts = [title_svg(title, LEFT, y0 - 8, width)]
    for v in _ticks(top):
        parts.append(f'<line x1="{LEFT}" y1="{y(v):.1f}" x2="{width - RIGHT}" y2="{y(v):.1f}" stroke="#eee"/>')
        parts.append(f'<text x="{LEFT - 6}" y="{y(v) + 4:.1f}" font-size="10" text-anchor="end">{v:g}</text>')
    parts.append(f'<line x1="{LEFT}" y1="{base}" x2="{width - RIGHT}" y2="{base}" stroke="#999"/>')
    if line:
        parts.append(
            f'<line x1="{LEFT}" y1="{y(line):.1f}" x2="{width - RIGHT}" y2="{y(line):.1f}" stroke="#a33" '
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


def date_format(times: list[datetime]) -> str:
    """The axis labels' format: dates with their year once the span crosses days (years apart, a campaign over a
    weekend), else the time of day with the day's date in full."""
    t0, t1 = min(times), max(times)
    if (t1 - t0).total_seconds() > 3 * 86400:
        return "%Y-%m-%d"
    return "%Y-%m-%d %H:%M" if t0.date() != t1.date() else "%H:%M"


def _date_axis(y: float, times: list[datetime], width: float = WIDTH) -> str:
    t0, t1 = min(times), max(times)
    narrow = width < WIDTH
    n = 2 if narrow else 4  # intervals: a phone has room for three dates
    labels = [t0] if t0 == t1 else [t0 + (t1 - t0) * k / n for k in range(n + 1)]
    span = (t1.timestamp() - t0.timestamp()) or 1.0
    fmt = date_format(times)
    parts = []
    for k, t in enumerate(labels):
        xx = LEFT + (t.timestamp() - t0.timestamp()) / span * (width - LEFT - RIGHT)
        anchor = "start" if narrow and k == 0 and len(labels) > 1 else "end" if narrow and k == n else "middle"
        parts.append(f'<text x="{xx:.1f}" y="{y}" font-size="10" text-anchor="{anchor}">{t:{fmt}}</text>')
    if fmt == "%H:%M":  # the day the times are on
        day = f"{t0:%Y-%m-%d} UTC"
        parts.append(f'<text x="{width - RIGHT}" y="{y + 13}" font-size="10" text-anchor="end">{day}</text>')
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
    return "".join(_trend(shown, times, width, css) for width, css in ((WIDTH, "wide"), (NARROW, "narrow")))


def _trend(shown: list, times: list[datetime], width: float, css: str) -> str:
    """The panels ``shown`` stacked in one SVG ``width`` px wide (the page shows the ``css`` class's at its width)."""
    parts, y0 = [], float(TOP)
    for title, series, line in shown:
        y0 += (len(title_lines(title, width)) - 1) * TITLE_LINE  # room for a wrapped title
        parts.append(_panel(y0, title, series, times, line, width) + _date_axis(y0 + PANEL + 14, times, width))
        y0 += PANEL + 44 + (13 if date_format(times) == "%H:%M" else 0)
    element = ' id="trend"' if css == "wide" else ""
    return (
        f'<svg{element} class="{css}" viewBox="0 0 {width} {y0:.0f}" width="100%" style="max-width:{width}px" '
        f'role="img" aria-label="accuracy and drift per calibration, over time" font-family="system-ui, sans-serif">'
        f"{''.join(parts)}</svg>"
    )
