"""The actuator page's history: accuracy and drift per campaign, against the right baseline."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.formats import sanitize
from app.db import crud
from app.db.models import Actuator, CalibrationJob, MeasurementSession
from app.db.session import make_engine, make_sessionmaker, upgrade_schema
from app.services.summary import ensure_summaries, result_summary, summary_with_drift
from app.web.history import drift_text, history
from app.web.plots import trend_svg
from factors.result.document import CalibrationResult
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.parameters import ParameterLayout
from kinematics.simulate import noise_for_level, simulate_campaign


@pytest.fixture(scope="module")
def results():
    """Two campaigns of one actuator (same true errors), the second after a 0.2 mm slip of leg 3."""
    paper = PRESETS["paper"]
    layout = ParameterLayout()
    theta = np.random.default_rng(4).uniform(-1, 1, layout.n_params)
    slipped = theta.copy()
    slipped[layout.names.index("dl3")] += 0.2  # leg 3's encoder slipped
    noise = noise_for_level("mid")
    first, second = (
        simulate_campaign(paper.geometry, paper.workspace, noise, n_samples=60, seed=s, true_parameters=t)
        for s, t in ((11, theta), (12, slipped))
    )
    return [sanitize(calibrate(c.session).to_dict()) for c in (first, second)]


@pytest.fixture
def db(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'history.db'}")
    upgrade_schema(engine)
    with make_sessionmaker(engine)() as session:
        session.add(Actuator(id=1, name="history", geometry={}))
        for k in range(1, 1000):
            session.add(MeasurementSession(id=k, actuator_id=1, content_type="x", raw="", document={}, n_samples=1))
        session.commit()
        yield session


def _complete(db, job_id: int, session_id: int, result: dict | None, status: str = "succeeded") -> CalibrationJob:
    """A calibration as the dispatcher stores it: its result, and its summary with the drift computed now."""
    job = CalibrationJob(id=job_id, session_id=session_id, actuator_id=1, status=status, result=result)
    db.add(job)
    db.commit()
    if result is not None and status == "succeeded":
        typed = CalibrationResult.from_dict(result)
        job.summary = summary_with_drift(db, job, result_summary(typed), lambda: typed)
        db.commit()
    return job


def _jobs(db) -> list[CalibrationJob]:
    jobs = crud.list_calibrations(db, 1)
    ensure_summaries(db, jobs)
    return jobs


def test_drift_is_against_the_previous_campaign_not_a_rerun(db, results):
    a, b = results
    _complete(db, 1, 1, a)
    _complete(db, 2, 1, a)  # re-runs session 1
    _complete(db, 3, 2, b)
    points = history(_jobs(db))
    assert points[1].drift_mm is None and points[2].drift_mm is None  # no other session before them
    moved = points[3]
    assert moved.drift_changed is True and 0.01 < moved.drift_mm < 1.0
    assert drift_text(moved).startswith("changed, command moves")
    assert not moved.validated and 0 < moved.accuracy_mm < 0.1  # leg misfit of the fit (mm)
    assert db.get(CalibrationJob, 3).summary["drift"]["from_id"] == 2  # stored at completion


def test_failed_rows_have_no_drift_and_every_succeeded_row_has_its_own(db, results):
    a, b = results
    _complete(db, 1, 1, a)
    for k in range(14):  # more rows than the page used to compute drift for
        _complete(db, 100 + k, 100 + k, b)
    _complete(db, 999, 999, None, status="failed")
    points = history(_jobs(db))
    assert points[999].accuracy_mm is None and drift_text(points[999]) == "-"
    assert sum(p.drift_mm is not None for p in points.values()) == 14


def test_other_geometry_revision_is_not_comparable(db, results):
    a, b = results
    joints = np.array(b["nominal"]["base_joints"], dtype=float)
    joints[0, 0] += 1.0  # a new revision of the actuator moved base joint 1 by 1 mm
    other = dict(b, nominal={**b["nominal"], "base_joints": joints.tolist()})
    _complete(db, 1, 1, a)
    _complete(db, 2, 2, other)
    points = history(_jobs(db))
    assert points[2].drift_mm is None and "no earlier comparable calibration" in drift_text(points[2])


def test_trend_draws_one_mark_per_calibration(db, results):
    a, b = results
    _complete(db, 1, 1, a)
    _complete(db, 2, 2, b)
    points = history(_jobs(db))
    from datetime import UTC, datetime

    dates = [datetime(2026, 11, 1, tzinfo=UTC), datetime(2026, 12, 1, tzinfo=UTC)]
    both = trend_svg([points[1], points[2]], dates, required_mm=0.05)
    svg, narrow = both.split("</svg>")[:2]  # the desktop's and the phone's
    assert 'class="wide"' in svg and 'class="narrow"' in narrow
    # two predicted accuracies (adequate: blue), two fit misfits, one drift (the slip: red, changed)
    assert svg.count("<circle") == 5 and svg.count('fill="#a33"') == 1 and svg.count('fill="#1f4e8c"') == 2
    assert narrow.count("<circle") == 5
    assert "predicted command error" in svg
    assert "2026-11-01" in svg and "2026-12-01" in svg and "required accuracy 0.05 mm" in svg  # dates, the line
    assert svg.count("(mm)") >= 2  # one panel per quantity, each with its unit
    assert trend_svg([points[1]], dates[:1]) == ""


def test_an_unreadable_stored_result_is_named_not_a_server_error(db, results):
    a, _ = results
    _complete(db, 1, 1, a)
    # stored by an older version, before summaries existed: read once when a list first shows it
    db.add(
        CalibrationJob(
            id=2,
            session_id=2,
            actuator_id=1,
            status="succeeded",
            result={"parameters": [{"name": "bogus", "value": 1.0}], "covariance": [[1.0]]},
        )
    )
    db.commit()
    points = history(_jobs(db))
    assert points[2].accuracy_mm is None and "result unreadable" in drift_text(points[2])
    assert points[1].accuracy_mm is not None


def test_chart_titles_fit_the_narrow_chart_and_dates_carry_their_year():
    from datetime import UTC, datetime

    from app.web.plots import CHAR_PX, LEFT, NARROW, date_format, title_lines

    title = "predicted command error (mm); red: the model misses an effect; dashed: required accuracy"
    lines = title_lines(title, NARROW)
    assert len(lines) >= 2 and " ".join(lines) == title.replace("; ", " ")
    assert all(LEFT + len(line) * CHAR_PX <= NARROW for line in lines)
    assert title_lines(title, 760) == [title]  # the desktop's chart has room for it
    day = datetime(2026, 12, 31, 22, tzinfo=UTC)
    assert date_format([day, datetime(2027, 1, 1, 3, tzinfo=UTC)]) == "%Y-%m-%d %H:%M"  # over midnight: the year
    assert date_format([day, datetime(2027, 3, 1, tzinfo=UTC)]) == "%Y-%m-%d"
    assert date_format([day, datetime(2026, 12, 31, 23, tzinfo=UTC)]) == "%H:%M"  # one day: its date below the axis
