"""The actuator page's collimation models: a row per model (rows, bad solutions, axes and terms, adequacy)."""

from __future__ import annotations

import html


def collimations_section(collimations: list) -> str:
    """The "Collimation models" section of the actuator page (empty without models)."""
    if not collimations:
        return ""
    rows = []
    for c in collimations:
        s = c.summary
        axes = "; ".join(f"{axis}: {', '.join(terms)}" for axis, terms in s["axes"].items())
        verdict = "adequate" if s["model_adequate"] else "NOT adequate"
        if s["confounded"]:
            verdict += "; temperature tracks time"
        rows.append(
            f"<tr><td>{c.id}</td><td>{c.created_at:%Y-%m-%d %H:%M}</td><td>{s['n_rows']}</td><td>{s['n_outliers']}</td>"
            f"<td>{html.escape(axes)}</td><td>{html.escape(verdict)}</td>"
            f'<td><a href="/v1/collimations/{c.id}/report">report</a></td></tr>'
        )
    return (
        '<h2>Collimation models</h2><div class="scroll"><table id="collimations"><tr><th>id</th><th>fitted (UTC)</th>'
        "<th>rows</th><th>bad solutions</th><th>axes: terms</th><th>verdict</th><th></th></tr>"
        + "".join(rows)
        + "</table></div>"
    )
