"""Collimation data from CSV: headers matched loosely, units converted from hints, into the collimation document
(:meth:`factors.collimation.data.CollimationData.from_dict` then validates it, the one validator).

A header names a column and may carry its unit: ``Z (um)``, ``tilt x [arcsec]``, ``Elevation (deg)``,
``T_struct (K)``, ``z_um``. Known names: elevation (``el``, ``elev``), temperature (``temp``, ``t``), time
(``timestamp``, ``date``, ``utc``), the axes ``x, y, z`` and ``rx, ry, rz`` (also ``tilt x``, ``roll``,
``pitch``, ``yaw``); a column map (``z_mm=Focus``) names the file's own headers. Several temperature columns
(structure sensors) are averaged when named with ``temperature_columns``. Other columns are ignored (a note
says which); an unknown unit is refused naming its column.
"""

from __future__ import annotations

import csv
import io
import math
import re
from typing import Any

from app.core.formats import csv_delimiter
from factors.collimation.data import AXES
from kinematics.errors import InputError

OURS = ("elevation_deg", "temperature_c", "time", *AXES)
LENGTH_MM = {"mm": 1.0, "um": 1e-3, "µm": 1e-3, "micron": 1e-3, "microns": 1e-3, "m": 1e3, "cm": 10.0, "nm": 1e-6}
ANGLE_DEG = {
    "deg": 1.0, "degree": 1.0, "degrees": 1.0, "°": 1.0, "arcsec": 1 / 3600, "asec": 1 / 3600, '"': 1 / 3600,
    "arcmin": 1 / 60, "amin": 1 / 60, "'": 1 / 60, "rad": 180 / math.pi, "mrad": 0.18 / math.pi,
    "urad": 1.8e-4 / math.pi, "µrad": 1.8e-4 / math.pi,
}  # fmt: skip
TEMPERATURE = {"c": 0.0, "degc": 0.0, "°c": 0.0, "celsius": 0.0, "k": -273.15, "kelvin": -273.15}
ALIASES = {
    "elevation": "elevation_deg", "el": "elevation_deg", "elev": "elevation_deg", "elevationdeg": "elevation_deg",
    "temperature": "temperature_c", "temp": "temperature_c", "t": "temperature_c", "temperaturec": "temperature_c",
    "time": "time", "timestamp": "time", "date": "time", "utc": "time", "datetime": "time",
    "x": "x_mm", "y": "y_mm", "z": "z_mm", "focus": "z_mm",
    "rx": "rx_deg", "ry": "ry_deg", "rz": "rz_deg", "tiltx": "rx_deg", "tilty": "ry_deg", "tiltz": "rz_deg",
    "roll": "rx_deg", "pitch": "ry_deg", "yaw": "rz_deg",
}  # fmt: skip
_HINT = re.compile(r"^(?P<name>.*?)\s*[\[(](?P<unit>[^\])]*)[\])]\s*$")


def _split(header: str) -> tuple[str, str | None]:
    """``"Z (um)"`` -> ("z", "um"); ``"z_um"`` -> ("z", "um"); ``"x_mm"`` -> ("x", "mm"); no unit: (name, None)."""
    match = _HINT.match(header.strip())
    name, unit = (match["name"], match["unit"].strip()) if match else (header.strip(), None)
    bare = re.sub(r"[\s\-./]+", "", name.lower())
    if unit is None and "_" in bare:
        stem, _, suffix = bare.rpartition("_")
        if suffix in LENGTH_MM or suffix in ANGLE_DEG or suffix in TEMPERATURE:
            bare, unit = stem, suffix
    return bare.replace("_", ""), unit


def _conversion(ours: str, header: str, unit: str | None):
    """value -> our unit, for column ``header`` holding ``ours``; an unknown unit refused naming the column."""
    key = None if unit is None else unit.lower().replace(" ", "")
    if ours == "time":
        return None
    if ours == "temperature_c":
        table, expected = TEMPERATURE, "C or K"
        if key is None or key in table:
            shift = table.get(key, 0.0) if key else 0.0
            return lambda v: v + shift
    elif ours.endswith("_mm"):
        table, expected = LENGTH_MM, "mm, um, cm or m"
        if key is None or key in table:
            scale = table[key] if key else 1.0
            return lambda v: v * scale
    else:  # angles, the elevation among them
        table, expected = ANGLE_DEG, "deg, arcmin, arcsec, rad, mrad or urad"
        if key is None or key in table:
            scale = table[key] if key else 1.0
            return lambda v: v * scale
    raise InputError("header", f"column {header!r}: unknown unit {unit!r} for {ours} (expected {expected})")


def _columns(header: list[str], columns: dict[str, str], temperature_columns: list[str]) -> dict[str, list[tuple]]:
    """ours -> [(index, conversion)] (several for an averaged temperature)."""
    found: dict[str, list[tuple]] = {}
    by_name = {h.strip(): k for k, h in enumerate(header)}
    for ours, theirs in columns.items():
        if theirs not in by_name:
            raise InputError("columns", f"{ours}={theirs!r}: no such column; the file has {list(by_name)}")
        found[ours] = [(by_name[theirs], _conversion(ours, theirs, _split(theirs)[1]))]
    if temperature_columns:
        missing = [t for t in temperature_columns if t not in by_name]
        if missing:
            raise InputError("temperature_columns", f"no columns {missing}; the file has {list(by_name)}")
        found["temperature_c"] = [
            (by_name[t], _conversion("temperature_c", t, _split(t)[1])) for t in temperature_columns
        ]
    mapped = {k for pairs in found.values() for k, _ in pairs}
    for k, h in enumerate(header):
        bare, unit = _split(h)
        ours = ALIASES.get(bare, bare if bare in OURS else None)
        if ours is None or k in mapped or ours in found:
            continue
        found[ours] = [(k, _conversion(ours, h, unit))]
    return found


def _value(cell: str, conversion, where: str, decimal_comma: bool) -> Any:
    text = cell.strip()
    if conversion is None:  # a time: seconds, or an ISO 8601 string (validated with the document)
        try:
            return float(text.replace(",", ".") if decimal_comma else text)
        except ValueError:
            return text
    try:
        value = float(text.replace(",", ".") if decimal_comma else text)
    except ValueError:
        raise InputError(where, f"{cell!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(where, f"{cell!r} is not a finite number")
    return conversion(value)


def parse_collimation_csv(
    text: str, columns: dict[str, str] | None = None, temperature_columns: list[str] | None = None,
    notes: list[str] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The collimation document (``{"rows": [...]}``, mm, deg, C) of a CSV text (module docstring).

    Raises:
        InputError: naming the column (``header``) or ``rows[k].field`` and the unit expected.
    """
    text = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").strip()
    if not text:
        raise InputError("body", "empty CSV")
    delimiter = csv_delimiter(text)
    try:
        rows = list(csv.reader(io.StringIO(text), delimiter=delimiter))
    except csv.Error as exc:
        raise InputError("body", f"unreadable CSV: {exc}") from None
    header = rows[0]
    found = _columns(header, columns or {}, temperature_columns or [])
    for required in ("elevation_deg", "temperature_c"):
        if required not in found:
            raise InputError("header", f"no {required} column among {header}: name it, or map it (--columns)")
    if not any(a in found for a in AXES):
        raise InputError("header", f"no pose axis among {header}: expected some of x, y, z, rx, ry, rz (with units)")
    used = {k for pairs in found.values() for k, _ in pairs}
    ignored = [h for k, h in enumerate(header) if k not in used]
    if ignored and notes is not None:
        notes.append(f"columns {ignored} are not collimation columns: ignored")
    out = []
    for n, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise InputError(f"rows[{n}]", f"line {n + 2} has {len(row)} fields, expected {len(header)}")
        record = {}
        for ours in OURS:
            if ours in found:
                values = [_value(row[k], conv, f"rows[{n}].{ours}", delimiter == ";") for k, conv in found[ours]]
                record[ours] = values[0] if len(values) == 1 else sum(values) / len(values)
        out.append(record)
    return {"rows": out}
