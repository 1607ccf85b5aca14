"""The report of a calibration with the backlash term (app.web.report_conditions.leg_terms_section)."""

from __future__ import annotations

from tests.app.api.test_backlash_commands import played  # noqa: F401  (the fixture: a machine with play)


def test_the_report_shows_the_backlash_per_leg_and_its_test(played):  # noqa: F811
    from app.services.use_cases import report_html

    _, result = played
    html = report_html(result)
    assert "Leg-space terms: backlash" in html and "approach directions taken as <b>sequence</b>" in html
    for k in result.backlash_mm:
        assert f"<td>{k:+.4f} +- " in html
    assert "<td>backlash</td>" in html and "<td>supported</td>" in html
