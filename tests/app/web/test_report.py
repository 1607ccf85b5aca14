"""The report answers first: names, date, conditions, verdict, accuracy before/after, re-measure list, drift."""

from __future__ import annotations

import base64
import csv
import io
import re
from dataclasses import replace
from datetime import datetime
from unittest import mock

import numpy as np
import pytest

from app.services.use_cases import validate
from app.web.report import ReportContext, render_report
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.parameters import ParameterLayout
from kinematics.simulate import noise_for_level, simulate_campaign

CONTEXT = ReportContext(
    actuator="QTT subreflector",
    session="session 7",
    date="2026-12-01 22:10 UTC",
    metadata={"instrument": "Leica AT960", "temperature_c": -3.5, "wind_m_s": 4, "notes": {"nested": "skipped"}},
)


@pytest.fixture(scope="module")
def campaigns():
    paper = PRESETS["paper"]
    truth = np.random.default_rng(8).uniform(-1, 1, ParameterLayout().n_params)
    return [
        simulate_campaign(
            paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=50, seed=s, true_parameters=truth
        )
        for s in (21, 22)
    ]


@pytest.fixture(scope="module")
def results(campaigns):
    first, second = (calibrate(c.session) for c in campaigns)
    return first, second.with_validation(validate(second, campaigns[1].validation))


def _cells(html: str, table_id: str) -> list[list[str]]:
    table = re.search(rf'<table id="{table_id}">(.*?)</table>', html, re.S).group(1)
    return [re.findall(r"<t[hd][^>]*>(.*?)</t[hd]>", row, re.S) for row in re.findall(r"<tr>(.*?)</tr>", table, re.S)]


def test_first_screen_answers_before_the_figures(results):
    previous, result = results
    html = render_report(result, previous, CONTEXT)
    first_figure = html.index("<img")
    ran = datetime.strptime(result.calibrated_at, "%Y-%m-%dT%H:%M:%SZ").strftime("%Y-%m-%d %H:%M UTC")
    for text in ("QTT subreflector / session 7", ran, "Leica AT960", 'id="verdict"', "Usable."):
        assert -1 < html.index(text) < first_figure, text
    assert "2026-12-01 22:10 UTC" not in html  # the calibration's own time, not the context's (the report's)
    older = render_report(replace(result, calibrated_at=""), previous, CONTEXT)  # a Result of an earlier version
    assert "QTT subreflector / session 7 / 2026-12-01 22:10 UTC" in older
    assert '<meta name="viewport" content="width=device-width, initial-scale=1">' in html  # phones: no 980 px shrink
    facts = dict(row for row in _cells(html, "facts") if len(row) == 2)
    assert facts["temperature (C)"] == "-3.5" and facts["wind (m/s)"] == "4" and "notes" not in facts
    assert facts["solver"].startswith("converged: the estimate is at the optimum")  # one plain sentence
    # validation present: before (nominal) and after (calibrated) on the held-out measurements, nominal far worse
    accuracy = _cells(html, "accuracy")
    held_out = next(row for row in accuracy if row[0].startswith("command position error"))
    assert "held-out measurements" in held_out[0]
    before, after = (float(cell.split(" / ")[0]) for cell in held_out[1:])
    assert before > 10 * after > 0
    assert result.validation.model.position_mean_mm == pytest.approx(after, rel=1e-3)
    assert html.index("Drift</b> against the previous calibration") < first_figure
    # same machine, two campaigns
    assert re.search(r"Drift</b> against the previous calibration[^:]*: no (practical )?change", html)
    # the only warning: the simulated held-out readings carry the paper's impulses (0.5 mm on 5 % of the components),
    # which the held-out evidence names; the calibration itself warns of nothing
    evidence = results[1].validation.evidence
    assert evidence.supported is False and evidence.supported_without_outliers is True
    assert re.findall(r"<li>held-out mean position error[^<]*</li>", html) == [f"<li>{evidence.statement}</li>"] * 2
    assert not results[1].warnings


def test_rejected_samples_are_counted_and_listed_for_remeasuring(results):
    _, result = results
    rejected = result.weights == 0
    html = render_report(result, None, CONTEXT)
    assert f"{int(rejected.sum())} pose components rejected as outliers" in html
    worst = [int(i) for i in np.flatnonzero(rejected.sum(axis=1) >= 3)]
    if worst:
        assert "Worth re-measuring: samples " + ", ".join(map(str, worst)) in html
    else:
        assert "No sample needs re-measuring" in html
    assert "no previous calibration to compare with" in html


def test_csv_downloads_carry_every_parameter_and_sample(results):
    _, result = results
    html = render_report(result, None, CONTEXT)
    links = dict(re.findall(r'download="([^"]+)" href="data:text/csv;base64,([^"]+)"', html))
    parameters = list(csv.DictReader(io.StringIO(base64.b64decode(links["parameters.csv"]).decode())))
    assert [p["name"] for p in parameters] == list(result.names)
    np.testing.assert_allclose([float(p["std"]) for p in parameters], result.std, rtol=1e-12)
    residuals = list(csv.reader(io.StringIO(base64.b64decode(links["residuals.csv"]).decode())))
    assert len(residuals) == 1 + result.weights.shape[0] and len(residuals[0]) == 1 + 6 + 6 + 6


def test_lists_are_collapsed_below_the_figures_and_every_parameter_is_labelled(results):
    import matplotlib.axes

    _, result = results
    labels = []
    original = matplotlib.axes.Axes.set_yticks

    def spy(self, ticks, tick_labels=None, **kwargs):
        if tick_labels is not None:
            labels.append(list(tick_labels))
        return original(self, ticks, tick_labels, **kwargs)

    with mock.patch.object(matplotlib.axes.Axes, "set_yticks", spy):
        html = render_report(result, None, CONTEXT)
    # the correlation matrix is labelled by leg (42 names at 6 points were unreadable), the order within a leg
    # block named once
    assert [f"leg {i}" for i in range(1, 7)] in labels

    last_figure = html.rindex("<img")
    assert html.index("<details><summary>Weakest parameter combinations") > last_figure
    assert html.index("<details><summary>Strong correlations") > last_figure


def test_a_result_the_gate_rejects_says_not_usable_first():
    from tests.conftest import corrupted_session

    result = calibrate(corrupted_session(), CalibrationOptions())
    assert not result.usable
    html = render_report(result, None, CONTEXT)
    verdict = re.search(r'<div id="verdict"[^>]*>(.*?)</div>', html, re.S).group(1)
    assert "NOT USABLE" in verdict and "rejected as outliers" in verdict
    assert all(reason.split(":")[0] in verdict for reason in result.quality.reasons)
    assert html.index('id="verdict"') < html.index("<img")


def test_the_report_reads_at_a_glance(results):
    """Title with actuator, session and date; a contents list; units on the residuals and the accuracy figure;
    the +-2 sigma bars explained; the solver stages and the raw metadata folded away."""
    previous, result = results
    html = render_report(result, previous, CONTEXT)
    title = re.search(r"<h1>(.*?)</h1>", html).group(1)
    assert "QTT subreflector" in title and "session 7" in title and result.calibrated_at[:10] in title
    assert html.index('id="contents"') < html.index('id="verdict"') and 'href="#figures"' in html
    assert "Residuals per axis against pose index (mm, deg)" in html
    assert "Predicted command accuracy over the workspace (mm, deg)" in html
    assert "weakly known along combinations the commands hardly depend on" in html
    assert "<summary>How each solver stage ended</summary>" in html and "tukey irls:" in html
    assert "Residuals in sigmas" in html  # the whitened view, second


def test_a_report_shows_the_adequacy_checks_and_an_automatic_term_choice():
    from app.web.report import render_report
    from factors.options import CalibrationOptions
    from factors.solve.pipeline import calibrate
    from kinematics.geometry import PRESETS
    from kinematics.simulate import noise_for_level
    from kinematics.simulate_conditions import simulate_conditions_campaign

    p = PRESETS["paper"]
    conditions = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0), (30.0, 18.0), (60.0, 8.0))
    c = simulate_conditions_campaign(p.geometry, p.workspace, noise_for_level("mid"), conditions, seed=0)
    html = render_report(calibrate(c.sessions, CalibrationOptions(terms="auto")))
    assert "Does the model describe the data?</b> yes" in html
    assert 'id="term-selection"' in html and "gravity+thermal" in html and "chosen" in html
    assert "What self-calibration cannot see" in html and "0.028 mm" in html


def test_the_report_shows_the_machines_repeatability_part_of_the_prediction(paper):
    """app/web/report.py: with the instrument's spec trusted, scatter beyond it is the machine's and the accuracy
    table says how much of the prediction it is."""
    from tests.factors.accuracy.test_repeatability import _session

    result = calibrate(_session(paper, 5, trusted=True))
    html = render_report(result)
    assert "of which the machine&#39;s repeatability" in html or "of which the machine's repeatability" in html
    assert "repeatability_mm" in html  # the prediction's basis names it
