"""The actuator page's live campaigns: a row per campaign and its predicted accuracy against poses measured."""

from __future__ import annotations

import html

from app.web.plots import NARROW, TITLE_LINE, _ticks, title_lines, title_svg

WIDTH, HEIGHT, LEFT, RIGHT, TOP, BOTTOM = 640, 180, 56, 16, 24, 30
SHOWN = 5  # campaigns plotted (the newest)


def campaign_svg(campaign) -> str:
    """Inline SVG: predicted mean position command error (mm) against samples measured, the target dashed; twice,
    for a desktop and a phone (the page's CSS shows one, :mod:`app.web.plots`)."""
    doc = campaign.document
    points = [(p["n_samples"], p["predicted_position_mm"]) for p in doc["history"] if p["predicted_position_mm"]]
    if not points:
        return '<p class="muted">No prediction yet: the first design is being measured.</p>'
    return "".join(_chart(campaign.id, points, doc["plan"]["target_position_mm"], w, css) for w, css in SIZES)


SIZES = ((WIDTH, "wide"), (NARROW, "narrow"))


def _chart(campaign_id: int, points: list, target: float | None, width: float, css: str) -> str:
    title = f"campaign {campaign_id}: predicted command error (mm) against samples measured; dashed: the target"
    top_y = TOP + (len(title_lines(title, width)) - 1) * TITLE_LINE  # room for a wrapped title
    height = HEIGHT + top_y - TOP
    n_max = max(max(n for n, _ in points), 1)
    top = max([v for _, v in points] + ([target] if target else [])) * 1.15

    def x(n: float) -> float:
        return LEFT + n / n_max * (width - LEFT - RIGHT)

    def y(v: float) -> float:
        return height - BOTTOM - v / top * (height - top_y - BOTTOM)

    parts = [title_svg(title, LEFT, top_y - 10, width)]
    for v in _ticks(top):
        parts.append(f'<line x1="{LEFT}" y1="{y(v):.1f}" x2="{width - RIGHT}" y2="{y(v):.1f}" stroke="#eee"/>')
        parts.append(f'<text x="{LEFT - 6}" y="{y(v) + 4:.1f}" font-size="10" text-anchor="end">{v:g}</text>')
    for n in _ticks(n_max):
        parts.append(f'<text x="{x(n):.1f}" y="{height - 10}" font-size="10" text-anchor="middle">{n:g}</text>')
    if target:
        parts.append(
            f'<line x1="{LEFT}" y1="{y(target):.1f}" x2="{width - RIGHT}" y2="{y(target):.1f}" '
            f'stroke="#a33" stroke-dasharray="6 4"><title>target {target:g} mm</title></line>'
        )
    path = " ".join(f"{x(n):.1f},{y(v):.1f}" for n, v in points)
    parts.append(f'<polyline points="{path}" fill="none" stroke="#1f4e8c"/>')
    for n, v in points:
        parts.append(
            f'<circle cx="{x(n):.1f}" cy="{y(v):.1f}" r="3" fill="#1f4e8c"><title>{n} samples: '
            f"predicted {v:.4g} mm</title></circle>"
        )
    return (
        f'<svg class="campaign {css}" viewBox="0 0 {width} {height:.0f}" width="100%" style="max-width:{width}px" '
        f'role="img" aria-label="campaign {campaign_id}: predicted accuracy against poses measured" '
        f'font-family="system-ui, sans-serif">{"".join(parts)}</svg>'
    )


def campaigns_section(campaigns: list) -> str:
    """The "Live campaigns" section of the actuator page (empty without campaigns)."""
    if not campaigns:
        return ""
    rows = []
    for c in campaigns:
        answer = c.document["answer"]
        predicted = answer["predicted_position_mm"]
        rows.append(
            f"<tr><td>{c.id}</td><td>{html.escape(c.status)}</td><td>{c.document['n_samples']}</td>"
            f"<td>{'' if predicted is None else f'{predicted:.4g}'}</td>"
            f"<td>{c.document['plan']['target_position_mm'] or ''}</td><td>{html.escape(answer['reason'])}</td>"
            f"<td>{c.calibration_id or ''}</td></tr>"
        )
    table = (
        '<div class="scroll"><table id="campaigns"><tr><th>campaign</th><th>status</th><th>samples</th>'
        "<th>predicted mm</th><th>target mm</th>"
        "<th>reason</th><th>calibration</th></tr>" + "".join(rows) + "</table></div>"
    )
    return "<h2>Live campaigns</h2>" + table + "".join(campaign_svg(c) for c in campaigns[:SHOWN])
