"""Several sessions combined into one (kinematics.campaign): the same measurement is counted once or refused,
never twice (the same session given twice predicted 0.0055 mm instead of 0.0081 on the main of 2026-12-18)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from kinematics.campaign import combine_sessions
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

P = PRESETS["paper"]


def _session(seed: int, n: int = 20):
    return simulate_campaign(P.geometry, P.workspace, noise_for_level("mid"), n_samples=n, seed=seed).session


def test_a_session_given_twice_is_refused_naming_both_samples():
    s = _session(1)
    with pytest.raises(InputError) as info:
        combine_sessions([s, _session(2), s])
    assert info.value.field == "sessions[2].samples[0]"
    assert "repeats sessions[0].samples[0]" in str(info.value) and "20 of its 20 samples" in str(info.value)


def test_one_repeated_sample_among_new_ones_is_named():
    a, b = _session(3), _session(4)
    b_legs, b_poses = b.leg_lengths.copy(), b.poses.copy()
    b_legs[7], b_poses[7] = a.leg_lengths[12], a.poses[12]
    with pytest.raises(InputError, match=r"repeats sessions\[0\]\.samples\[12\] \(1 of its 20"):
        combine_sessions([a, replace(b, leg_lengths=b_legs, poses=b_poses)])


def test_different_sessions_combine():
    combined = combine_sessions([_session(5), _session(6)])
    assert combined.n_samples == 40 and set(combined.session_index.tolist()) == {0, 1}
