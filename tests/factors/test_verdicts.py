"""Each verdict the product prints (converged, usable, changed, held-out, designed) on the cases that once got
it wrong, seeded; the rates over many trials are in ``subcal bench verdicts`` (BENCHMARKS.md, "verdicts")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from benchmarks.verdicts import drift_pair, simulated_session, tracker_view
from factors.drift.compare import compare
from factors.options import CalibrationOptions
from factors.solve.gauss_newton import CONVERGED, COULD_NOT_DECREASE, ITERATION_LIMIT, STALLED
from factors.solve.pipeline import calibrate
from kinematics.errors import InputError
from kinematics.geometry import PRESETS, Geometry
from kinematics.inverse import leg_lengths
from kinematics.session import Noise


def test_an_unchanged_machine_in_base_and_tracker_frame_is_not_changed_in_either_order():
    # the rate (<= 5 %) is test_drift_targets_over_seeded_trials'; here the gauge no longer reads as drift:
    # before, p = 1e-47 and a 1.42 mm "command change" for this very case
    for k in range(3):
        base, tracker = drift_pair("paper", k, "base", "tracker", slip_mm=0.0)
        for a, b in ((base, tracker), (tracker, base)):
            d = compare(a, b)
            assert d.p_value > 1e-4 and d.command_change["position_mm"]["mean"] < 0.05, d.verdict
            assert not d.same_convention and d.to_dict()["parameters"] == []  # no parameter table across frames
            # the noise-only command change is of the size of the predicted errors, not the 1.4 mm of the gauge
            assert d.command_change["position_mm"]["noise_mean"] < 3 * d.threshold["position_mm"]


def test_a_slip_is_changed_attributed_and_above_the_practical_threshold():
    a, b = drift_pair("paper", 7, "base", "base", slip_mm=0.1, leg=3)
    d = compare(a, b)
    assert d.changed and d.significant_change and d.above_threshold, d.verdict
    assert d.attribution["leg"] == 3 and d.attribution["explains"]
    assert abs(d.attribution["change"]["dl3"] - 0.1) < 4 * d.attribution["std"]["dl3"]
    assert "changed" in d.verdict


def test_drift_on_a_machine_with_backlash_cannot_tell_without_the_term_and_sees_a_slip_with_it():
    """Backlash 0.03 mm in both calibrations' machine (factors/drift/compare.py): without the term neither model
    describes its data, so a slip of 0.1 mm is "cannot tell", never "changed" alone; with the backlash term both
    are adequate, the slip is changed and named, and the unchanged pair is not changed (seeds 0-1)."""
    for seed in range(2):
        error = ("backlash", 0.03)
        d = compare(*drift_pair("paper", seed, "base", "base", 0.1, leg=2, leg_error=error))
        assert d.cannot_tell and not d.changed, d.verdict
        termed = drift_pair("paper", seed, "base", "base", 0.1, leg=2, leg_error=error, terms=["backlash"])
        assert all(r.leg_terms.terms == ("backlash",) for r in termed)
        d = compare(*termed)
        assert d.changed and not d.cannot_tell and d.attribution["leg"] == 2, d.verdict
        d = compare(*drift_pair("paper", seed, "base", "base", 0.0, leg_error=error, terms=["backlash"]))
        assert not d.changed and not d.cannot_tell, d.verdict


def test_a_significant_change_below_a_practical_threshold_is_not_changed():
    a, b = drift_pair("paper", 8, "base", "base", slip_mm=0.1, leg=2)
    d = compare(a, b, threshold_mm=1.0, threshold_deg=1.0)
    assert d.significant_change and not d.above_threshold and not d.changed
    assert d.verdict.startswith("no practical change") and d.threshold["basis"] == "given"


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["paper", "large-stroke"])
def test_drift_targets_over_seeded_trials(preset):
    """Unchanged, base vs tracker in both orders: changed in <= 5 %; a 0.1 mm slip: found and named in >= 95 %."""
    false_alarms, found = [], []
    for k in range(20):
        base, tracker = drift_pair(preset, 100 + k, "base", "tracker", slip_mm=0.0)
        false_alarms += [compare(base, tracker).changed, compare(tracker, base).changed]
        leg = 1 + k % 6
        a, b = drift_pair(preset, 200 + k, "base", "base", slip_mm=0.1, leg=leg)
        d = compare(a, b)
        found.append(d.changed and d.attribution["leg"] == leg and d.attribution["explains"])
    assert np.mean(false_alarms) <= 0.05, false_alarms
    assert np.mean(found) >= 0.95, found


def test_noise_declared_huge_and_kept_is_not_usable():
    session = simulated_session("paper", 3)
    huge = replace(session, noise=Noise(1000.0, 90.0))
    r = calibrate(huge, CalibrationOptions(estimate_noise=False))
    assert not r.usable
    assert any("the declared noise does not fit the data" in reason for reason in r.quality.reasons), r.quality
    learned = calibrate(huge)  # learned, the estimate is held at 1/100 of the declaration: still far too large
    assert any("held at that limit" in w for w in learned.warnings), learned.warnings


def test_noise_free_data_on_another_geometry_are_usable():
    session = simulated_session("large-stroke", 4, true_sigmas=(0.0, 0.0), declared=Noise(0.01, 0.001))
    r = calibrate(session)
    assert r.usable and r.converged, r.quality
    assert any("better than declared" in w or "held at that limit" in w for w in r.warnings), r.warnings


def test_poses_computed_from_the_commands_are_refused():
    session = simulated_session("large-stroke", 5)
    computed = replace(session, leg_lengths=leg_lengths(session.geometry, session.poses))  # the nominal's IK
    with pytest.raises(InputError, match="computed from the commands"):
        calibrate(computed)
    tracker = tracker_view(computed, 5)
    with pytest.raises(InputError, match="computed from the commands"):
        calibrate(tracker)


def test_an_iteration_limit_is_not_converged_and_fails_the_gate():
    session = simulated_session("paper", 6, impulses=0.0)
    r = calibrate(session, CalibrationOptions(method="least-squares", max_iterations=1))
    assert not r.converged and r.terminations["lm"].status == ITERATION_LIMIT
    assert not r.usable and any("did not converge" in reason for reason in r.quality.reasons)


def test_lm_giving_up_at_maximum_damping_is_judged_by_where_it_stopped():
    # GTSAM stops when it "cannot decrease error with maximum lambda" and does not tell that from convergence:
    # the verdict asks whether the stop is at the optimum
    from factors.solve import lm

    session = simulated_session("paper", 6, impulses=0.0)
    options = CalibrationOptions(method="least-squares")
    done = calibrate(session, options)
    problem = __import__("factors.solve.pipeline", fromlist=["build_problem"]).build_problem(session, options)
    weights = np.ones((session.n_samples, 6))

    class GaveUp:  # what GTSAM's optimizer reports after giving up at its damping limit
        def iterations(self):
            return 3

        def lambda_(self):
            return 1e6

    params = lm.lm_params(options)
    stop = lm._stop_reason(GaveUp(), params, options)
    assert stop == COULD_NOT_DECREASE
    from factors.problem.core import State
    from factors.solve.covariance import final_linearization
    from factors.solve.leg_factor import BatchEvaluator, build_graph

    evaluator = BatchEvaluator(problem, problem.preconditioner(problem.initial_state(), weights))
    graph = build_graph(evaluator)

    def verdict(state, stop):
        linear = final_linearization(graph, evaluator.values(state), evaluator.keys)
        return lm._termination(state, options, linear, stop, True, 1.0, 3, 0)

    away = verdict(problem.initial_state(), stop)
    assert away.status == COULD_NOT_DECREASE and not away.converged and "could not decrease" in away.message
    at = verdict(State(done.theta), stop)
    assert at.converged and "could not decrease the error at its maximum damping" in at.message
    stalled = verdict(problem.initial_state(), CONVERGED)
    assert stalled.status == STALLED


def test_a_converged_result_says_how_each_stage_stopped():
    r = calibrate(simulated_session("paper", 7))
    assert r.converged and set(r.terminations) == {"huber_irls", "tukey_irls", "noise_rounds", "lm"}
    assert all(t.converged for t in r.terminations.values())
    assert r.to_dict()["termination"]["lm"]["status"] == 1


def test_robust_stages_out_of_iterations_are_warned_about():
    r = calibrate(simulated_session("paper", 8), CalibrationOptions(irls_max_iterations=1))
    assert not r.terminations["huber_irls"].converged or not r.terminations["tukey_irls"].converged
    assert any("did not converge" in w for w in r.warnings), r.warnings


def test_reregistration_uses_the_calibrations_robust_options():
    from factors.result.registration import reregister

    first = simulated_session("paper", 9, frame="tracker")
    result = calibrate(first)
    day2 = simulated_session("paper", 10, machine_seed=9, frame="tracker", moved=True)
    strict = calibrate(first, CalibrationOptions(tukey_c=2.0))
    loose = reregister(result, day2)
    tight = reregister(strict, day2)
    assert loose.converged and tight.converged
    assert tight.rejected_components > loose.rejected_components  # c = 2 rejects more than 3.5


def test_an_unavailable_model_covariance_gives_a_null_registration_covariance():
    from factors.result.registration import reregister

    result = calibrate(simulated_session("paper", 11, frame="tracker"))
    broken = replace(result, covariance=np.full_like(result.covariance, np.nan))
    fit = reregister(broken, simulated_session("paper", 12, machine_seed=11, frame="tracker", moved=True))
    assert np.all(np.isnan(fit.registration.base_T_tracker_covariance))  # null in JSON, never zeros
    assert any("covariance unavailable" in w for w in fit.warnings)


def test_too_little_redundancy_is_refused_at_the_start_saying_how_many_samples():
    for n in (7, 8):  # 42 or 48 equations for 42 unknowns: no outlier can be found, no noise learned
        session = simulated_session("paper", 13, n_samples=n, impulses=0.0)
        with pytest.raises(InputError, match="at least 9 are needed") as info:
            calibrate(session, CalibrationOptions(prior_sigma_mm=None))
        assert info.value.field == "samples" and f"{n} samples" in str(info.value)
    assert calibrate(simulated_session("paper", 13, n_samples=9, impulses=0.0)).converged


def test_validation_on_the_calibrations_own_samples_is_refused_or_marked_in_sample():
    from app.services.use_cases import validate

    session = simulated_session("paper", 14)
    result = calibrate(session)
    with pytest.raises(InputError, match="no held-out accuracy"):
        validate(result, session)
    marked = validate(result, session, allow_in_sample=True)
    assert marked.in_sample and marked.to_dict()["in_sample"] is True
    held_out = validate(result, simulated_session("paper", 15))
    assert not held_out.in_sample


def test_designs_stay_inside_the_declared_stroke_and_workspace():
    from app.services.use_cases import design
    from kinematics.geometry import workspace_for

    paper = PRESETS["paper"].geometry
    doc = paper.to_dict()
    doc["stroke_mm"] = [640.0, 680.0]
    narrow = Geometry.from_dict(doc)
    out = design(narrow, workspace_for(narrow), Noise(0.0167, 0.00167), 30, candidates=3000)
    from kinematics.rotations import poses_deg_to_rad

    poses = poses_deg_to_rad(np.array(out["poses"]))
    legs = leg_lengths(narrow, poses)
    assert legs.min() >= 640.0 and legs.max() <= 680.0
    half = narrow.workspace.half_range
    assert np.all(np.abs(poses - narrow.home_pose) <= half * (1 + 1e-9))
    doc["stroke_mm"] = [500.0, 600.0]  # home legs are 657.5 mm
    with pytest.raises(InputError, match="must include the home pose"):
        design(Geometry.from_dict(doc), workspace_for(paper), Noise(0.0167, 0.00167), 30)


def test_a_machine_with_backlash_is_usable_at_its_widened_prediction_unless_more_is_required():
    """A play of 0.03 mm (seeds 0-1): without the term the model fails its adequacy checks and the gate, which
    acts on adequacy only against a required accuracy, keeps it usable at its widened prediction (bench
    verdicts: realised within 2x of that prediction, not of the covariance's); a required 0.02 mm below the
    widened prediction makes it not usable, naming why; with the backlash term the model is adequate and
    usable."""
    from kinematics.simulate_leg_errors import with_leg_error

    for seed in range(2):
        session = with_leg_error(simulated_session("paper", 500 + seed), "backlash", 0.03, seed=seed)
        plain = calibrate(session)
        assert plain.usable and plain.accuracy.model_adequate is False
        assert plain.accuracy.predicted_position_mm > 0.02
        required = calibrate(session, CalibrationOptions(required_accuracy_mm=0.02))
        assert not required.usable and any("0.02" in reason for reason in required.quality.reasons)
        termed = calibrate(session, CalibrationOptions(terms=["backlash"]))
        assert termed.usable and termed.accuracy.model_adequate and termed.leg_terms.terms == ("backlash",)
