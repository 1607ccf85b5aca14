"""The command table (factors/collimation/table.py): legs over an elevation x temperature grid from a calibrated
actuator with condition terms and a collimation model; each leg's 1-sigma from both covariances to first order,
checked against sampling both; a grid leaving the declared stroke or workspace refused naming its point; the
polynomial form's error over the grid stated and small."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from factors.collimation.fit import fit_collimation
from factors.collimation.simulate import simulate_collimation
from factors.collimation.table import command_table, grid
from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.campaign import combine_sessions
from kinematics.errors import InputError
from kinematics.geometry import get_preset
from kinematics.inverse import leg_lengths_at
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign

PROTOCOL = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))


@cache
def _calibrated():
    p = get_preset("paper")
    campaign = simulate_conditions_campaign(p.geometry, p.workspace, noise_for_level("mid"), PROTOCOL, 30, seed=4)
    return calibrate(combine_sessions(campaign.sessions), CalibrationOptions(terms=["gravity", "thermal"]))


@cache
def _collimation():
    return fit_collimation(simulate_collimation(80, seed=9).data, ("1", "sin_el", "cos_el", "T"))


def test_leg_sigmas_match_sampling_both_covariances():
    result, model = _calibrated(), _collimation()
    E, T = np.array([25.0, 60.0, 85.0]), np.array([3.0, 12.0])
    table = command_table(result, model, E, T)
    rng = np.random.default_rng(12)
    theta = rng.multivariate_normal(result.theta, np.nan_to_num(result.covariance), 600)
    draws = []
    for k in range(theta.shape[0]):
        blocks = result.layout.blocks(theta[k])
        geometry = result.nominal.with_parameters(result.layout.static_part(theta[k]))
        terms = _terms_at(result, blocks)
        offsets = np.zeros((table.poses.shape[0], 6))
        for a, axis in enumerate(("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")):
            if axis in model.axes:
                fit = model.axes[axis]
                beta = rng.multivariate_normal(fit.coefficients, fit.covariance)
                offsets[:, a] = model.design(axis, table.elevation_deg, table.temperature_c) @ beta
        home = np.r_[result.model.home_pose[:3], np.rad2deg(result.model.home_pose[3:])]
        poses = home + offsets
        rad = np.c_[poses[:, :3], np.deg2rad(poses[:, 3:])]
        draws.append(leg_lengths_at(geometry, rad, terms, np.c_[table.elevation_deg, table.temperature_c]))
    sampled = np.std(np.array(draws), axis=0)
    ratio = sampled / table.sigma_mm
    assert ratio.min() > 0.85 and ratio.max() < 1.15, ratio  # 600 draws: ~3 % sampling error of a 1-sigma


def _terms_at(result, blocks):
    from dataclasses import replace

    terms = result.condition_terms
    layout = result.layout
    gravity = blocks[:, [layout.column("ga"), layout.column("gb")]]
    return replace(terms, gravity=gravity, thermal=blocks[:, layout.column("ta")])


def test_the_table_commands_what_the_models_say_and_its_polynomial_fits_the_grid():
    result, model = _calibrated(), _collimation()
    E, T = grid("15:90:5", "elevations", "deg"), grid("-10:30:10", "temperatures", "C")
    table = command_table(result, model, E, T)
    assert table.leg_lengths.shape == (E.size * T.size, 6) and np.all(table.sigma_mm > 0)
    k = 7 * T.size + 2  # elevation 50, temperature 10
    predicted, _ = model.predict(50.0, 10.0)
    assert table.poses[k, 2] == pytest.approx(result.model.home_pose[2] + predicted["z_mm"]["value"][0], abs=1e-12)
    assert table.polynomial["l1"]["max_error_mm"] < 1e-3  # the legs are smooth in (el, T) over this grid
    assert any("rz_deg" in note for note in table.notes)  # not in the collimation model: held at home
    assert any("outside the fitted range" in w for w in table.warnings)  # -10 and 30 C: the data had 1-15 C


def test_a_grid_point_the_actuator_cannot_command_is_refused_naming_it():
    result, model = _calibrated(), _collimation()
    far = fit_collimation(simulate_collimation(80, seed=9).data, ("1", "sin_el", "cos_el", "T"))
    shifted = {**far.axes}
    z = shifted["z_mm"]
    from dataclasses import replace

    shifted["z_mm"] = replace(z, coefficients=z.coefficients + np.array([400.0, 0, 0, 0]))

    with pytest.raises(InputError) as caught:
        command_table(result, replace(far, axes=shifted), np.array([30.0, 60.0]), np.array([5.0]))
    assert caught.value.field == "grid[elevation_deg=30, temperature_c=5]", caught.value.field
    assert "narrow the grid" in caught.value.message
    with pytest.raises(InputError, match="start:stop:step"):
        grid("90:15:5", "elevations", "deg")
    assert model is not None


def test_a_model_with_leg_terms_commands_them_in_the_table_as_inverse_kinematics_does():
    """Gravity, thermal and the stroke term (kept whether supported or not): each grid point's legs are the
    inverse kinematics' with the leg terms (the backlash at the play's middle), and the notes say so."""
    from app.services.use_cases import inverse_kinematics

    p = get_preset("paper")
    campaign = simulate_conditions_campaign(p.geometry, p.workspace, noise_for_level("mid"), PROTOCOL, 30, seed=4)
    options = CalibrationOptions(terms=["gravity", "thermal", "stroke"], drop_unsupported_terms=False)
    result = calibrate(combine_sessions(campaign.sessions), options)
    E, T = np.array([25.0, 60.0]), np.array([12.0])
    table = command_table(result, _collimation(), E, T)
    assert any("commands include the leg terms (stroke)" in n for n in table.notes)
    legs = result.leg_correction("none")
    for k in range(table.poses.shape[0]):
        at = np.array([table.elevation_deg[k], table.temperature_c[k]])
        answer = inverse_kinematics(result.model, table.poses[k : k + 1], terms=result.condition_terms, conditions=at,
                                    leg_terms=legs)  # fmt: skip
        np.testing.assert_allclose(table.leg_lengths[k], answer["leg_lengths"][0], atol=1e-9)
    without = leg_lengths_at(result.model, np.c_[table.poses[:, :3], np.deg2rad(table.poses[:, 3:])],
                             result.condition_terms, np.c_[table.elevation_deg, table.temperature_c])  # fmt: skip
    assert np.max(np.abs(table.leg_lengths - without)) > 1e-6  # the term moved them
