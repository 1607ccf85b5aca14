"""The actuator page's history: accuracy and drift per campaign, against the right baseline."""

from __future__ import annotations

import numpy as np
import pytest

from app.db.models import CalibrationJob
from app.formats import sanitize
from app.history import MAX_DRIFT_ROWS, drift_text, history, trend_svg
from factors.solver import calibrate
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


def _job(job_id: int, session_id: int, result: dict | None, status: str = "succeeded") -> CalibrationJob:
    return CalibrationJob(id=job_id, session_id=session_id, actuator_id=1, status=status, result=result)


def test_drift_is_against_the_previous_campaign_not_a_rerun(results):
    a, b = results
    jobs = [_job(3, 2, b), _job(2, 1, a), _job(1, 1, a)]  # newest first; job 2 re-runs session 1
    points = history(jobs)
    assert points[1].drift_mm is None and points[2].drift_mm is None  # no other session before them
    moved = points[3]
    assert moved.drift_changed is True and 0.01 < moved.drift_mm < 1.0
    assert drift_text(moved).startswith("changed, command moves")
    assert not moved.validated and 0 < moved.accuracy_mm < 0.1  # leg misfit of the fit (mm)


def test_failed_and_older_rows_have_no_drift(results):
    a, b = results
    jobs = [*[_job(100 + k, 100 + k, b) for k in range(MAX_DRIFT_ROWS + 2)][::-1], _job(1, 1, a)]
    jobs.insert(0, _job(999, 999, None, status="failed"))
    points = history(jobs)
    assert points[999].accuracy_mm is None and drift_text(points[999]) == "-"
    with_drift = [p for p in points.values() if p.drift_mm is not None]
    assert len(with_drift) == MAX_DRIFT_ROWS - 1  # the newest row (failed) uses one of the slots


def test_other_geometry_revision_is_not_comparable(results):
    a, b = results
    joints = np.array(b["nominal"]["base_joints"], dtype=float)
    joints[0, 0] += 1.0  # a new revision of the actuator moved base joint 1 by 1 mm
    other = dict(b, nominal={**b["nominal"], "base_joints": joints.tolist()})
    points = history([_job(2, 2, other), _job(1, 1, a)])
    assert points[2].drift_mm is None and "different nominal geometries" in drift_text(points[2])


def test_trend_draws_one_mark_per_calibration(results):
    a, b = results
    points = history([_job(2, 2, b), _job(1, 1, a)])
    svg = trend_svg([points[1], points[2]])
    assert svg.count("<circle") == 2 and svg.count("<rect") == 1 and 'fill="#a33"' in svg
    assert trend_svg([points[1]]) == ""


def test_an_unreadable_stored_result_is_named_not_a_server_error(results):
    a, _ = results
    points = history(
        [_job(2, 2, {"parameters": [{"name": "bogus", "value": 1.0}], "covariance": [[1.0]]}), _job(1, 1, a)]
    )
    assert points[2].accuracy_mm is None and "result unreadable" in drift_text(points[2])
    assert points[1].accuracy_mm is not None
