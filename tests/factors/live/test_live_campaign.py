"""The live campaign's kernel: the update solves the batch problem, the deletion statistic is chi-square(6) on clean
data and finds a spoiled reading, the prediction is the accuracy block's figure, the next poses stay inside the
declared limits, and a plan without a target is refused naming the field."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from factors.live.campaign import CampaignPlan, campaign_step, first_poses
from factors.live.estimate import live_estimate
from factors.live.next_pose import campaign_candidates
from factors.options import CalibrationOptions
from factors.solve.pipeline import build_problem, calibrate
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.limits import leg_limits
from kinematics.session import Session
from kinematics.simulate import noise_for_level, reachable_poses

NOISE = noise_for_level("mid")


def session_of(preset: str, n: int, seed: int, spoil: int | None = None) -> Session:
    nominal = PRESETS[preset].geometry
    rng = np.random.default_rng(seed)
    truth = nominal.with_parameters(rng.uniform(-1, 1, 42))
    poses = reachable_poses(nominal, PRESETS[preset].workspace, n, 1.0, rng, truth)
    measured = poses + rng.standard_normal(poses.shape) * NOISE.pose_sigmas
    if spoil is not None:
        measured[spoil, 1] += 6 * NOISE.position_mm
    return Session(nominal, NOISE, leg_lengths(truth, poses), measured)


def test_the_update_reaches_the_batch_estimate_from_the_previous_solution():
    session = session_of("large-stroke", 40, 0)
    options = CalibrationOptions(method="least-squares")
    batch = calibrate(session, options)
    previous = live_estimate(
        build_problem(
            Session(**{**session.__dict__, "leg_lengths": session.leg_lengths[:36], "poses": session.poses[:36]}),
            options,
        )
    ).state
    est = live_estimate(build_problem(session, options), previous)
    assert est.termination.converged and not est.set_aside.any()
    assert np.allclose(est.state.theta, batch.theta, atol=1e-3 * np.sqrt(np.diag(batch.covariance)).min())


def test_the_deletion_statistic_is_chi_square_6_on_clean_data_and_finds_a_spoiled_reading():
    t = np.concatenate(
        [live_estimate(build_problem(session_of("paper", 40, s), CalibrationOptions())).statistic for s in range(6)]
    )
    assert stats.kstest(t, stats.chi2(6).cdf).pvalue > 0.01  # whatever the leverage
    est = live_estimate(build_problem(session_of("paper", 40, 7, spoil=12), CalibrationOptions()))
    assert np.flatnonzero(est.set_aside).tolist() == [12]


def test_the_prediction_is_the_accuracy_blocks_covariance_figure():
    session = session_of("paper", 50, 1)
    options = CalibrationOptions(method="least-squares", estimate_noise=False)
    plan = CampaignPlan(target_position_mm=1e-4, max_poses=60)
    step = campaign_step(plan, session, options, None, campaign_candidates(session.geometry), np.zeros((0, 6)))
    batch = calibrate(session, options)
    # the batch keeps the declared noise; the campaign learns one scale of it
    expected = batch.accuracy.covariance_position_mm * np.sqrt(step.estimate.variance_factor)
    assert step.predicted_position_mm == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("preset", ["paper", "large-stroke"])
def test_the_next_poses_stay_inside_the_declared_stroke_and_workspace(preset):
    nominal = PRESETS[preset].geometry
    candidates = campaign_candidates(nominal)
    plan = CampaignPlan(target_position_mm=0.01, batch=6)
    first = first_poses(plan, nominal, NOISE, CalibrationOptions(), "base", candidates)
    assert len(first.next_poses) == 9  # 42 parameters and 10 redundant observations
    session = session_of(preset, 20, 2)
    step = campaign_step(plan, session, CalibrationOptions(), None, candidates, first.next_poses)
    assert len(step.next_poses) == 6 and not step.done
    low, high = leg_limits(nominal)
    for poses in (first.next_poses, step.next_poses):
        legs = leg_lengths(nominal, poses)
        assert np.all((legs >= low) & (legs <= high))
        if nominal.workspace is not None:
            assert np.all(np.abs(poses - nominal.home_pose) <= nominal.workspace.half_range * (1 + 1e-9))


def test_a_plan_needs_a_target_and_positive_limits():
    with pytest.raises(InputError) as err:
        CampaignPlan.from_dict({})
    assert err.value.field == "target_position_mm" and "needs a target" in err.value.message
    with pytest.raises(InputError) as err:
        CampaignPlan.from_dict({"target_position_mm": 0.01, "batch": 0})
    assert err.value.field == "batch" and "greater than or equal to 1" in err.value.message
    with pytest.raises(InputError) as err:
        CampaignPlan.from_dict({"target_position_mm": 0.01, "batches": 2})
    assert "batches" in err.value.message and "max_poses" in err.value.message  # the known fields listed
    assert (
        CampaignPlan.from_dict({"target_orientation_deg": 0.01}).max_poses
        == CampaignPlan.model_fields["max_poses"].default
    )


def test_an_unreachable_target_stops_with_the_noise_floor_reason():
    session = session_of("paper", 40, 3)
    plan = CampaignPlan(target_position_mm=1e-4, max_poses=60)
    step = campaign_step(
        plan, session, CalibrationOptions(), None, campaign_candidates(session.geometry), np.zeros((0, 6))
    )
    assert step.done and step.reason.startswith("the target is below what this noise allows")
    assert step.poses_needed > 60


def test_a_tracker_frame_campaign_predicts_the_batch_figure_modulo_re_framing():
    from kinematics.transforms import invert, matrix_pose, pose_matrix

    session = session_of("paper", 30, 4)
    tracker_T_base = invert(pose_matrix(np.array([2000.0, -1500.0, 300.0, 0.1, -0.2, 0.7])))
    tracked = Session(
        session.geometry,
        NOISE,
        session.leg_lengths,
        matrix_pose(tracker_T_base @ pose_matrix(session.poses)),
        frame="tracker",
    )
    plan = CampaignPlan(target_position_mm=0.004, max_poses=500)
    step = campaign_step(
        plan, tracked, CalibrationOptions(), None, campaign_candidates(session.geometry), np.zeros((0, 6))
    )
    assert step.estimate.termination.converged and not step.done
    batch = calibrate(tracked)
    # modulo re-framing: a few thousandths of a mm, not the gauge's millimetre
    assert step.predicted_position_mm == pytest.approx(batch.accuracy.covariance_position_mm, rel=0.1)
    assert step.predicted_position_mm < 0.05


def test_poses_computed_from_the_commands_stop_the_campaign_with_check_the_data():
    nominal = PRESETS["paper"].geometry
    poses = reachable_poses(nominal, PRESETS["paper"].workspace, 14, 1.0, np.random.default_rng(8), nominal)
    computed = Session(nominal, NOISE, leg_lengths(nominal, poses), poses)
    step = campaign_step(
        CampaignPlan(target_position_mm=0.01),
        computed,
        CalibrationOptions(),
        None,
        campaign_candidates(nominal),
        np.zeros((0, 6)),
    )
    assert step.done and step.reason.startswith("check the data")


def test_a_third_of_the_readings_spoiled_are_all_set_aside_and_the_noise_stays_learned_right():
    """Eleven of 33 readings moved by 30 sigma: setting aside one sample per round left three in the estimate, whose
    noise came out 4.6x the true and stopped the campaign on "the target is below what this noise allows"."""
    from factors.live.simulation import run_simulated_campaign

    paper = PRESETS["paper"]
    plan = CampaignPlan(target_position_mm=0.015, max_poses=120)
    run = run_simulated_campaign(plan, paper.geometry, NOISE, impulse_probability=0.2, impulse_sigma=30.0, seed=5)
    last = run.steps[-1]
    assert last.done and last.reason.startswith("target reached"), last.reason
    spoiled = np.flatnonzero(run.impulses)
    assert spoiled.size >= 8
    assert np.flatnonzero(last.estimate.set_aside).tolist() == spoiled.tolist()
    assert 0.7 < last.estimate.noise.position_mm / NOISE.position_mm < 1.3
    batch = calibrate(run.session)
    assert 0.7 < batch.noise.estimated.position_mm / NOISE.position_mm < 1.3  # the batch agrees on the noise


def test_a_done_answer_asks_for_no_pose():
    from factors.live.simulation import run_simulated_campaign

    paper = PRESETS["paper"]
    plan = CampaignPlan(target_position_mm=0.015, max_poses=120)
    run = run_simulated_campaign(plan, paper.geometry, NOISE, impulse_probability=0.2, impulse_sigma=30.0, seed=1)
    answer = run.steps[-1].summary()
    assert answer["done"] and answer["next_poses"] == []
    assert answer["outliers"], "the seed must leave a suspect in the done answer for this test to say anything"
    for outlier in answer["outliers"]:
        assert "next_poses" not in outlier["suggestion"] and "re-measure" not in outlier["suggestion"]
        assert "the campaign is done without measuring it again" in outlier["suggestion"]


def test_a_trusted_instrument_spec_makes_the_machines_scatter_part_of_the_stop_rule():
    """factors/live/campaign.py: legs that add 0.02 mm (1 sigma) to every command make the poses reached scatter
    ~0.037 mm in command error whatever the calibration; declared as the instrument's noise the campaign calls a
    0.03 mm target reached, with the instrument's spec trusted it says the machine's repeatability is above it."""
    from factors.live.campaign import CampaignPlan
    from factors.live.simulation import run_simulated_campaign
    from kinematics.geometry import PRESETS
    from kinematics.session import Noise
    from kinematics.simulate import noise_for_level

    mid, paper = noise_for_level("mid"), PRESETS["paper"]
    plan = CampaignPlan(target_position_mm=0.03, max_poses=150, batch=6)
    for trusted, expected in ((False, "target reached"), (True, "the machine's repeatability")):
        declared = Noise(mid.position_mm, mid.orientation_deg, instrument_trusted=trusted)
        for seed in range(3):
            run = run_simulated_campaign(plan, paper.geometry, declared, seed=seed, leg_error_mm=0.02)
            assert expected in run.steps[-1].reason, (trusted, seed, run.steps[-1].reason)


def test_a_campaign_on_actuators_with_play_says_the_target_needs_a_term_the_model_lacks():
    """factors/live/campaign.py: with a 0.03 mm play in each leg's nut the covariance's prediction reaches a 0.02 mm
    target while the machine's error does not; the campaign's leg-space tests name backlash instead of "target
    reached". On the same machines without the play it says "target reached"."""
    from factors.live.campaign import MODEL_LACKS, REACHED
    from factors.live.simulation import run_simulated_campaign
    from kinematics.simulate_leg_errors import ActuatorError

    plan = CampaignPlan(target_position_mm=0.02, max_poses=150, batch=4)
    paper, mid = PRESETS["paper"], noise_for_level("mid")
    for seed in range(3):
        play = (ActuatorError(kind="backlash", size=0.03, seed=seed),)
        reason = run_simulated_campaign(plan, paper.geometry, mid, seed=seed, actuators=play).steps[-1].reason
        assert reason.startswith(MODEL_LACKS) and "backlash" in reason, (seed, reason)
        assert run_simulated_campaign(plan, paper.geometry, mid, seed=seed).steps[-1].reason.startswith(REACHED)


def test_what_the_live_model_lacks_includes_a_pitch_error_at_the_declared_lead():
    # a 0.03 mm pitch error at a 7 mm lead, off the pitch test's grid: named with the lead declared, not without
    from kinematics.simulate_leg_errors import with_leg_error

    session = with_leg_error(session_of("paper", 50, 3), "pitch", 0.03, lead_mm=7.0, seed=3)
    est = live_estimate(build_problem(session, CalibrationOptions()))
    assert any("at a lead of 7 mm (the declared lead)" in effect for effect in est.lacking(7.0))
    assert not any("periodic" in effect for effect in est.lacking())
