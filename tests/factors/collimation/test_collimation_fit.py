"""The collimation fit (factors/collimation/fit.py, model.py, data.py) on simulated data with a known truth: bad
wavefront solutions found whole, coefficient errors as large as their standard errors say, terms chosen by
blocked cross-validation, temperature confounded with time said and the prediction widened, bad input refused
naming the row and field, and the model document read back to the same predictions."""

from __future__ import annotations

import numpy as np
import pytest

from factors.collimation.data import CollimationData
from factors.collimation.fit import fit_collimation
from factors.collimation.model import CollimationModel
from factors.collimation.simulate import simulate_collimation
from kinematics.errors import InputError

TERMS = ("1", "sin_el", "cos_el", "T")


def test_bad_solutions_are_set_aside_whole_and_clean_rows_kept():
    found, false_alarms, clean = 0, 0, 0
    for seed in range(10):
        sim = simulate_collimation(150, seed=seed, bad_share=0.04)
        flagged = np.zeros(sim.data.n_rows, dtype=bool)
        flagged[fit_collimation(sim.data, TERMS).outliers] = True
        found += int((flagged & sim.bad).sum())
        false_alarms += int((flagged & ~sim.bad).sum())
        clean += int((~sim.bad).sum())
    assert found == 10 * 6  # every spoiled row (8-20 sigma on every axis)
    assert false_alarms / clean < 0.005, false_alarms  # the threshold's 1e-3 per clean row, with room


def test_coefficient_errors_match_their_standard_errors_over_seeds():
    z = []
    for seed in range(40):
        sim = simulate_collimation(120, seed=100 + seed)
        model = fit_collimation(sim.data, TERMS)
        for axis, fit in model.axes.items():
            truth = np.array([sim.truth[axis][t] for t in fit.terms])
            z.extend((fit.coefficients - truth) / np.sqrt(np.diag(fit.covariance)))
    z = np.array(z)
    assert abs(z.mean()) < 0.1 and 0.85 < z.std() < 1.15, (z.mean(), z.std())


def test_auto_keeps_the_thermal_term_the_truth_has_and_adds_no_drift_it_lacks():
    sim = simulate_collimation(200, seed=7)
    model = fit_collimation(sim.data, "auto")
    assert "T" in model.axes["z_mm"].terms and "time" not in model.axes["z_mm"].terms
    table = model.axes["z_mm"].candidates
    assert sum(c["chosen"] for c in table) == 1 and len(table) == 16


def test_temperature_that_tracks_time_is_said_and_widens_the_prediction():
    confounded = fit_collimation(simulate_collimation(150, seed=3, confounded=True).data, TERMS)
    plain = fit_collimation(simulate_collimation(150, seed=3).data, TERMS)
    assert confounded.confounded and abs(confounded.temperature_time_r) > 0.8
    assert not plain.confounded and "cannot be told" not in " ".join(plain.warnings)
    assert any("cannot be told from a drift in time" in w for w in confounded.warnings)
    # at a temperature the data met at another time, the two readings (temperature, drift) disagree
    at_start = confounded.ranges["time_days"][0] * 86400 + confounded.time_origin_s
    wide, _ = confounded.predict(50.0, confounded.ranges["temperature_c"][1], at_start)
    narrow = {a: np.sqrt(f.prediction_scale**2) for a, f in confounded.axes.items()}
    assert wide["z_mm"]["sigma"][0] > 2 * narrow["z_mm"], (wide["z_mm"]["sigma"], narrow["z_mm"])


def test_a_prediction_carries_the_held_out_scale_and_warns_outside_the_fitted_range():
    sim = simulate_collimation(150, seed=11)
    model = fit_collimation(sim.data, TERMS)
    inside, warnings = model.predict(45.0, 8.0)
    assert warnings == []
    for axis, fit in model.axes.items():
        assert inside[axis]["sigma"][0] >= fit.prediction_scale >= fit.scale * 0.999
    _, warnings = model.predict(5.0, 40.0)
    assert any("elevation_deg outside the fitted range" in w for w in warnings)
    assert any("temperature_c outside the fitted range" in w for w in warnings)


def test_predicted_error_matches_the_held_out_error_of_new_solutions():
    ratios = []
    for seed in range(20):
        sim = simulate_collimation(120, seed=200 + seed)
        model = fit_collimation(sim.data, TERMS)
        rng = np.random.default_rng(seed)
        el, T = rng.uniform(20, 85, 200), rng.uniform(*model.ranges["temperature_c"], 200)
        t = np.full(200, sim.data.time_s.max())
        truth = sim.true_values(el, T, t)
        predicted, _ = model.predict(el, T, t)
        for axis in model.axes:
            new = truth[axis] + rng.normal(0, sim.noise[axis], 200)  # a new solution at each point
            ratios.append(np.sqrt(np.mean((new - predicted[axis]["value"]) ** 2 / predicted[axis]["sigma"] ** 2)))
    assert 0.9 < np.median(ratios) < 1.1, np.median(ratios)


def test_the_model_document_reads_back_to_the_same_predictions():
    model = fit_collimation(simulate_collimation(100, seed=5, confounded=True).data, "auto")
    again = CollimationModel.from_dict(model.to_dict())
    a, wa = model.predict([30.0, 60.0], [5.0, 12.0])
    b, wb = again.predict([30.0, 60.0], [5.0, 12.0])
    assert wa == wb
    for axis in a:
        np.testing.assert_allclose(a[axis]["value"], b[axis]["value"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a[axis]["sigma"], b[axis]["sigma"], rtol=1e-9)


def _doc(n: int = 12, **row_extra) -> dict:
    rows = [
        {"elevation_deg": 20.0 + 5 * k, "temperature_c": 5.0 + 0.3 * k, "z_mm": 0.1 * k, **row_extra} for k in range(n)
    ]
    return {"rows": rows}


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        (lambda d: d.update(rows=d["rows"][:6]), "rows", "at least 7"),
        (lambda d: [r.update(elevation_deg=45.0) for r in d["rows"]], "rows.elevation_deg", "spans 0 deg"),
        (lambda d: d["rows"][3].update(z_mm=float("nan")), "rows[3].z_mm", "finite"),
        (lambda d: d["rows"][4].pop("temperature_c"), "rows[4]", "missing ['temperature_c']"),
        (lambda d: d["rows"][5].update(x_mm=0.1), "rows[5]", "extra ['x_mm']"),
        (lambda d: d["rows"][2].update(temperature_c=288.0), "rows[2].temperature_c", "Kelvin"),
        (lambda d: d["rows"][1].update(z_mm="1.2"), "rows[1].z_mm", "expected a number (mm)"),
    ],
)
def test_bad_collimation_data_is_refused_naming_the_row_and_field(change, field, words):
    doc = _doc()
    change(doc)
    with pytest.raises(InputError) as caught:
        fit_collimation(CollimationData.from_dict(doc), TERMS)
    assert caught.value.field == field and words in caught.value.message, (caught.value.field, caught.value.message)


def test_a_drift_term_without_times_and_an_unknown_term_are_refused():
    data = CollimationData.from_dict(_doc())
    with pytest.raises(InputError, match="needs a time in every row"):
        fit_collimation(data, ("1", "sin_el", "cos_el", "time"))
    with pytest.raises(InputError, match="unknown terms"):
        fit_collimation(data, ("1", "sin_el", "cos", "T"))
    with pytest.raises(InputError, match="has no time zone") as caught:
        CollimationData.from_dict(_doc(time="2026-11-02T21:14:00"))
    assert caught.value.field == "rows[0].time"
