"""Collimation CSV (app/core/collimation_csv.py): headers matched loosely with their units converted, several
temperature sensors averaged, a column map, European exports, and an unknown unit refused naming its column."""

from __future__ import annotations

import pytest

from app.core.collimation_csv import parse_collimation_csv
from factors.collimation.data import CollimationData
from kinematics.errors import InputError


def test_units_in_headers_are_converted_to_mm_deg_and_celsius():
    text = "Elevation [rad],Temp (K),Focus,tilt y (arcmin),X_um,note\n0.5,283.15,1.5,6,250,a\n"
    text += "1.0,284.15,1.6,-3,-100,b\n"
    notes: list[str] = []
    doc = parse_collimation_csv(text, {"z_mm": "Focus"}, notes=notes)
    first = doc["rows"][0]
    assert first["elevation_deg"] == pytest.approx(28.64788975654116)
    assert first["temperature_c"] == pytest.approx(10.0) and first["z_mm"] == 1.5
    assert first["ry_deg"] == pytest.approx(0.1) and first["x_mm"] == pytest.approx(0.25)
    assert notes == ["columns ['note'] are not collimation columns: ignored"]
    assert CollimationData.from_dict(doc).axes == ("x_mm", "z_mm", "ry_deg")


def test_temperature_sensors_are_averaged_and_european_exports_read():
    text = "EL;T1 (C);T2 (C);time;Z (mm)\n30;4,0;6,0;2026-11-02T21:14:00Z;1,25\n60;5,0;7,0;2026-11-02T22:14:00Z;1,5\n"
    doc = parse_collimation_csv(text, temperature_columns=["T1 (C)", "T2 (C)"])
    assert [r["temperature_c"] for r in doc["rows"]] == [5.0, 6.0] and doc["rows"][0]["z_mm"] == 1.25
    data = CollimationData.from_dict(doc)
    assert data.time_s[1] - data.time_s[0] == 3600.0


def test_an_unknown_unit_is_refused_naming_its_column():
    with pytest.raises(InputError) as caught:
        parse_collimation_csv("EL (deg),T (C),Z (inch)\n30,5,1\n")
    assert caught.value.field == "header" and "'Z (inch)'" in caught.value.message and "mm, um" in caught.value.message
    with pytest.raises(InputError, match="no such column"):
        parse_collimation_csv("EL,T,Z\n30,5,1\n", {"z_mm": "Focus"})
