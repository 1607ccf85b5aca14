"""What the machine adds (factors/accuracy/repeatability.py): scatter beyond a trusted instrument spec becomes a
leg error every command carries, ``repeatability_mm`` in the prediction; without the flag the prediction keeps
the excess as the instrument's and says what the machine would add; clean data add nothing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from factors.solve.pipeline import calibrate
from kinematics.jacobians import dl_dq
from kinematics.session import Noise
from kinematics.simulate import noise_for_level, simulate_campaign, workspace_poses

LEG_ERROR_MM = 0.02  # 1 sigma per leg and command: backlash-like, random from pose to pose


def _session(paper, seed: int, trusted: bool, leg_error_mm: float = LEG_ERROR_MM):
    s = simulate_campaign(paper.geometry, paper.workspace, noise_for_level("mid"), 60, seed=seed).session
    legs = s.leg_lengths + np.random.default_rng(seed).normal(0, leg_error_mm, s.leg_lengths.shape)
    noise = Noise(s.noise.position_mm, s.noise.orientation_deg, instrument_trusted=trusted)
    return replace(s, leg_lengths=legs, noise=noise)


def _true_repeatability(paper) -> float:
    inverse = np.linalg.inv(dl_dq(paper.geometry, workspace_poses(paper.geometry, 200)))
    P = LEG_ERROR_MM**2 * inverse @ np.swapaxes(inverse, 1, 2)
    return float(np.mean(np.sqrt(np.trace(P[:, :3, :3], axis1=1, axis2=2))))


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_scatter_beyond_a_trusted_instrument_is_a_repeatability_every_command_carries(paper, seed):
    a = calibrate(_session(paper, seed, trusted=True)).accuracy
    truth = _true_repeatability(paper)
    assert 0.7 * truth < a.repeatability_mm < 1.5 * truth, (a.repeatability_mm, truth)
    assert a.predicted_position_mm**2 >= a.covariance_position_mm**2 + (0.9 * a.repeatability_mm) ** 2
    assert "repeatability_mm" in a.predicted_basis and "the machine's" in a.repeatability["statement"]


def test_without_a_trusted_spec_the_excess_stays_the_instruments_and_the_answer_says_so(paper):
    a = calibrate(_session(paper, 5, trusted=False)).accuracy
    assert a.repeatability_mm is None and a.predicted_position_mm < 1.05 * a.covariance_position_mm
    assert "taken as the instrument's" in a.predicted_basis
    assert "declare noise.instrument_trusted" in a.repeatability["statement"]


def test_clean_data_against_a_trusted_spec_add_no_repeatability(paper):
    for seed in range(20, 26):
        a = calibrate(_session(paper, seed, trusted=True, leg_error_mm=0.0)).accuracy
        assert a.repeatability is None and a.repeatability_mm is None, (seed, a.repeatability)


def test_the_trusted_flag_round_trips_and_is_checked():
    doc = Noise(0.0167, 0.00167, instrument_trusted=True).to_dict()
    assert doc["instrument_trusted"] is True and Noise.from_dict(doc).instrument_trusted
    assert "instrument_trusted" not in Noise(0.0167, 0.00167).to_dict()
    from kinematics.errors import InputError

    with pytest.raises(InputError, match=r"noise\.instrument_trusted: Input should be a valid boolean"):
        Noise.from_dict({"position_mm": 0.01, "orientation_deg": 0.001, "instrument_trusted": "yes"})
