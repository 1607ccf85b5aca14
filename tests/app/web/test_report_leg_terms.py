"""The report and the YAML export of a calibration with leg terms (app.web.report_conditions.leg_terms_section,
app.services.export)."""

from __future__ import annotations

from tests.app.api.test_backlash_commands import played  # noqa: F401  (the fixture: a machine with play)


def test_the_report_shows_the_backlash_per_leg_and_its_test(played):  # noqa: F811
    from app.services.use_cases import report_html

    _, result = played
    html = report_html(result)
    assert "Leg-space terms</h2>" in html and "backlash k (mm" in html
    assert "approach directions taken as <b>sequence</b>" in html
    for k in result.backlash_mm:
        assert f"<td>{k:+.4f} +- " in html
    assert "<td>backlash</td>" in html and "<td>supported</td>" in html


def test_the_report_and_the_yaml_export_carry_the_pitch_and_stroke_coefficients():
    """Each leg term's coefficients per leg (report: +- 2 sigma; YAML: value, sigma and the command formula)."""
    import yaml

    from app.services.export import export_model
    from app.services.use_cases import report_html
    from factors.options import CalibrationOptions
    from factors.solve.pipeline import calibrate
    from kinematics.geometry import PRESETS
    from kinematics.simulate import noise_for_level
    from kinematics.simulate_mismatch import draw_truth, simulate_mismatch_campaign

    p = PRESETS["large-stroke"]
    c = simulate_mismatch_campaign(
        p.geometry, p.workspace, noise_for_level("mid"), draw_truth(p.geometry, "stroke", 2, 0.15), ((45.0, 10.0),),
        n_samples=50, seed=2,
    )  # fmt: skip
    options = CalibrationOptions(terms=["pitch", "stroke"], pitch_lead_mm=5.0, drop_unsupported_terms=False)
    result = calibrate(c.sessions[0], options)
    html = report_html(result)
    for title in ("pitch sine (mm", "pitch cosine (mm", "stroke u (mm", "stroke u^2 (mm"):
        assert title in html
    square = result.layout.blocks(result.theta)[:, result.layout.column("sq")]
    assert all(f"<td>{q:+.4f} +- " in html for q in square)
    doc = yaml.safe_load(export_model(result, "yaml")[0])["subcal_model"]
    assert "sin(2 pi l_i / 5)" in doc["leg_terms_command"] and "stroke_square_mm_i u_i^2" in doc["leg_terms_command"]
    assert doc["pitch_lead_mm"] == 5.0 and doc["stroke_range_mm"] == [list(r) for r in p.geometry.stroke_mm.tolist()]
    legs = doc["legs"]
    assert [leg["stroke_square_mm"] for leg in legs] == [float(q) for q in square]
    keys = {"pitch_sin_mm", "pitch_cos_mm", "stroke_linear_mm", "stroke_square_sigma_mm"}
    assert all(keys <= set(leg) for leg in legs)
