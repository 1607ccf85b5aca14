import numpy as np
import pytest

from kinematics.design import design_poses, evaluate, information_blocks, validation_weight
from kinematics.inverse import leg_lengths
from kinematics.simulate import latin_hypercube_poses, noise_for_level


@pytest.mark.parametrize("criterion", ["d-optimal", "validation"])
def test_designed_poses_beat_latin_hypercube(paper, criterion):
    noise = noise_for_level("mid")
    d = design_poses(paper.geometry, paper.workspace, noise, 30, criterion=criterion, n_candidates=800)
    lower, upper = paper.workspace.bounds(paper.geometry.home_pose)
    assert d.poses.shape == (30, 6) and np.all(d.poses >= lower) and np.all(d.poses <= upper)
    P = np.eye(42) / 100
    _, Q_pos = validation_weight(paper.geometry, paper.workspace, noise)
    lhs = [
        evaluate(
            information_blocks(
                paper.geometry,
                latin_hypercube_poses(paper.workspace, paper.geometry.home_pose, 30, 1.0, np.random.default_rng(s)),
                noise,
            ),
            P,
            Q_pos,
        )
        for s in range(5)
    ]
    best_lhs_logdet = max(x[0] for x in lhs)
    best_lhs_rms = min(x[1] for x in lhs)
    assert d.log_det > best_lhs_logdet
    assert d.predicted_rms_mm < best_lhs_rms


def test_greedy_updates_match_direct_evaluation(paper):
    noise = noise_for_level("mid")
    d = design_poses(paper.geometry, paper.workspace, noise, 12, n_candidates=300, seed=3)
    A = information_blocks(paper.geometry, d.poses, noise)
    logdet, _ = evaluate(A, np.eye(42) / 100, np.eye(42))
    assert logdet == pytest.approx(d.log_det, rel=1e-12)


def test_stroke_limits_are_respected(paper):
    noise = noise_for_level("mid")
    home = leg_lengths(paper.geometry, paper.geometry.home_pose)
    stroke = (home.min() - 45.0, home.max() + 45.0)
    d = design_poses(paper.geometry, paper.workspace, noise, 10, n_candidates=500, stroke_mm=stroke)
    legs = leg_lengths(paper.geometry, d.poses)
    assert legs.min() >= stroke[0] and legs.max() <= stroke[1]
    from kinematics.errors import InputError

    with pytest.raises(InputError, match="must include the home pose"):
        design_poses(paper.geometry, paper.workspace, noise, 10, n_candidates=100, stroke_mm=(0, 1))
    # a stroke that holds home and hardly anything else: the design says it found too few candidates
    tight = (home.min() - 1e-3, home.max() + 1e-3)
    with pytest.raises(ValueError, match="n_candidates"):
        design_poses(paper.geometry, paper.workspace, noise, 10, n_candidates=100, stroke_mm=tight)
    with pytest.raises(ValueError, match="criterion"):
        design_poses(paper.geometry, paper.workspace, noise, 10, criterion="e-optimal")
