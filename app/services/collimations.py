"""Collimation models and command tables, as both front ends call them (docs/collimation.md).

The CLI and the REST service read the same documents with the same validators: collimation data as CSV
(:mod:`app.core.collimation_csv`) or JSON (:meth:`factors.collimation.data.CollimationData.from_dict`), terms as
``"1,sin_el,cos_el,T"`` or ``"auto"``, grids as ``start:stop:step``. Documents in and out: mm, deg, C.
"""

from __future__ import annotations

from typing import Any

from app.core.collimation_csv import parse_collimation_csv
from app.core.formats import parse_column_map, parse_json, sanitize
from factors.collimation.data import ROW_FIELDS, CollimationData, parse_time
from factors.collimation.fit import fit_collimation
from factors.collimation.model import CollimationModel
from factors.collimation.schema import TERMS
from factors.collimation.table import command_table, grid
from kinematics.errors import InputError


def parse_terms(text: str | None) -> tuple[str, ...] | str:
    """``"auto"`` or a tuple of basis terms from ``"1,sin_el,cos_el,T"`` (the default when empty).

    Raises:
        InputError: naming ``terms``.
    """
    if text is None or not text.strip():
        return ("1", "sin_el", "cos_el", "T")
    if text.strip() == "auto":
        return "auto"
    terms = tuple(t.strip() for t in text.split(",") if t.strip())
    unknown = [t for t in terms if t not in TERMS]
    if unknown:
        raise InputError("terms", f"unknown terms {unknown}; known {list(TERMS)} (or auto)")
    return terms


def read_data(
    text: str, csv: bool, columns: str | None = None, temperature_columns: str | None = None
) -> tuple[CollimationData, list[str]]:
    """Collimation data from a CSV or JSON text, and notes (columns ignored).

    Raises:
        InputError: naming the column or ``rows[k].field`` and the unit expected.
    """
    notes: list[str] = []
    if csv:
        names = [t.strip() for t in temperature_columns.split(",")] if temperature_columns else None
        mapping = parse_column_map(columns, "columns", ROW_FIELDS)
        doc = parse_collimation_csv(text, mapping, names, notes)
    else:
        if columns or temperature_columns:
            raise InputError("columns", "column maps and temperature columns apply to CSV data only")
        doc = parse_json(text)
    return CollimationData.from_dict(doc), notes


def fit_document(
    text: str, csv: bool, terms: str | None = None, columns: str | None = None, temperature_columns: str | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the model document, the data document) of a collimation upload: parsed, fitted (a pool process runs it).

    Raises:
        InputError: naming the field; nothing is stored then.
    """
    data, notes = read_data(text, csv, columns, temperature_columns)
    model = fit_collimation(data, parse_terms(terms))
    doc = model.to_dict()
    doc["warnings"] = [*notes, *doc["warnings"]]
    return sanitize(doc), sanitize(data.to_dict())


def predict_document(model: CollimationModel, elevation_deg: float, temperature_c: float, time=None) -> dict:
    """``{"x_mm": {"value", "sigma"}, ..., "warnings": [...]}`` at one point (axis units; deg, C, seconds/ISO)."""
    time_s = None if time is None else parse_time(_number_or_text(time), "time")
    predicted, warnings = model.predict(elevation_deg, temperature_c, time_s)
    out: dict[str, Any] = {
        axis: {"value": float(v["value"][0]), "sigma": float(v["sigma"][0])} for axis, v in predicted.items()
    }
    out["warnings"] = warnings
    return out


def _number_or_text(value: Any) -> Any:
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def table_of(result: Any, collimation: CollimationModel, elevations: str, temperatures: str, time=None):
    """The :class:`factors.collimation.table.CommandTable` of a Result and a collimation model over the grids
    ``elevations`` (deg) and ``temperatures`` (C), as ``start:stop:step`` or ``a,b,c``.

    Raises:
        InputError: a grid point the actuator cannot command (named), a malformed grid.
    """
    E = grid(elevations, "elevations", "deg")
    T = grid(temperatures, "temperatures", "C")
    time_s = None if time is None else parse_time(_number_or_text(time), "time")
    return command_table(result, collimation, E, T, time_s)


def command_table_document(
    result_text: str, collimation: dict[str, Any], elevations: str, temperatures: str, time=None
) -> dict[str, Any]:
    """``{"table": <rows, polynomial, notes, warnings>, "csv": <the rows as CSV>}`` of a stored Result (its JSON
    text: parsed here, in a pool process) and a stored collimation model document.

    Raises:
        InputError: naming the grid point the actuator cannot command, or the malformed field.
    """
    import json

    from factors.result.document import CalibrationResult

    result = CalibrationResult.from_dict(json.loads(result_text), "result")
    table = table_of(result, CollimationModel.from_dict(collimation, "collimation"), elevations, temperatures, time)
    return {"table": sanitize(table.to_dict()), "csv": table.to_csv()}
