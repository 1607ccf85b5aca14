"""Collimation data: the hexapod pose that collimated the beam, logged at many elevations and temperatures.

A telescope closes its wavefront-sensor (or holography) loop at an elevation and logs the pose of the subreflector
that made the beam best: one row per solution. The document (docs/collimation.md)::

    {"rows": [{"elevation_deg": 35.0, "temperature_c": 8.2, "time": "2026-11-02T21:14:00Z",
               "x_mm": 0.12, "z_mm": -1.31, "rx_deg": 0.004}, ...],
     "metadata": {...}}

Every row carries ``elevation_deg`` (deg) and ``temperature_c`` (degrees Celsius), optionally ``time`` (ISO 8601
with a zone, or seconds), and the same subset of the pose axes :data:`AXES` (mm and deg): the platform's pose in
the base frame as an offset from the actuator's home pose, the way control software logs hexapod positions
(``z_mm = 0`` is home). :meth:`CollimationData.from_dict` is
the one validator; CSV files are turned into this document first (:mod:`app.core.collimation_csv`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np

from kinematics.errors import InputError, unknown_fields
from kinematics.noise import number

AXES = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")
AXIS_UNITS = {"x_mm": "mm", "y_mm": "mm", "z_mm": "mm", "rx_deg": "deg", "ry_deg": "deg", "rz_deg": "deg"}
ROW_FIELDS = ("elevation_deg", "temperature_c", "time", *AXES)
ELEVATION_RANGE_DEG = (-90.0, 180.0)
TEMPERATURE_RANGE_C = (-100.0, 100.0)
AXIS_LIMITS = {"mm": 1e4, "deg": 90.0}  # |value| beyond: a unit mistake, not a collimation


@dataclass(frozen=True, kw_only=True)
class CollimationData:
    """Rows of collimation solutions, in file order.

    Attributes:
        elevation_deg: (N,) telescope elevation, deg.
        temperature_c: (N,) structure temperature, C.
        time_s: (N,) seconds (since the epoch for ISO times, else as given), or None when no row has a time.
        values: axis name (:data:`AXES` order) -> (N,) value, mm or deg.
        metadata: free-form JSON object.
    """

    elevation_deg: np.ndarray
    temperature_c: np.ndarray
    time_s: np.ndarray | None
    values: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_rows(self) -> int:
        """Number of rows N."""
        return int(self.elevation_deg.shape[0])

    @property
    def axes(self) -> tuple[str, ...]:
        """The fitted pose axes, in :data:`AXES` order."""
        return tuple(self.values)

    def order(self) -> np.ndarray:
        """(N,) row indices in time order (file order without times; ties keep file order)."""
        if self.time_s is None:
            return np.arange(self.n_rows)
        return np.argsort(self.time_s, kind="stable")

    def to_dict(self) -> dict[str, Any]:
        """The document (times as seconds)."""
        rows = []
        for k in range(self.n_rows):
            row: dict[str, Any] = {
                "elevation_deg": float(self.elevation_deg[k]),
                "temperature_c": float(self.temperature_c[k]),
            }
            if self.time_s is not None:
                row["time"] = float(self.time_s[k])
            row.update({axis: float(v[k]) for axis, v in self.values.items()})
            rows.append(row)
        return {"rows": rows, "metadata": self.metadata}

    @classmethod
    def from_dict(cls, doc: Any) -> CollimationData:
        """Parse and validate a collimation document.

        Raises:
            InputError: naming ``rows[k].field``, what was expected and the unit.
        """
        if not isinstance(doc, dict):
            raise InputError("", 'expected a collimation object {"rows": [...], "metadata": {...}}')
        extra = set(doc) - {"rows", "metadata"}
        if extra:
            raise InputError("", unknown_fields(extra, ("metadata", "rows")))
        rows = doc.get("rows")
        if not isinstance(rows, list) or not rows:
            raise InputError("rows", "expected a non-empty list of {elevation_deg, temperature_c, x_mm, ...}")
        metadata = doc.get("metadata", {})
        if not isinstance(metadata, dict):
            raise InputError("metadata", "expected a JSON object")
        first = rows[0] if isinstance(rows[0], dict) else {}
        axes = tuple(a for a in AXES if a in first)
        if not axes:
            raise InputError("rows[0]", f"no pose axis: give at least one of {list(AXES)} (mm, deg)")
        timed = "time" in first
        columns = {name: np.empty(len(rows)) for name in ("elevation_deg", "temperature_c", "time", *axes)}
        for k, row in enumerate(rows):
            _row(row, k, axes, timed, columns)
        _check_ranges(columns)
        values = {a: columns[a] for a in axes}
        return cls(
            elevation_deg=columns["elevation_deg"],
            temperature_c=columns["temperature_c"],
            time_s=columns["time"] if timed else None,
            values=values,
            metadata=metadata,
        )


def _row(row: Any, k: int, axes: tuple[str, ...], timed: bool, columns: dict[str, np.ndarray]) -> None:
    """Row ``k`` into ``columns``, refused naming ``rows[k]`` when its fields differ from the first row's."""
    where = f"rows[{k}]"
    if not isinstance(row, dict):
        raise InputError(where, "expected an object {elevation_deg, temperature_c, x_mm, ...}")
    extra = set(row) - set(ROW_FIELDS)
    if extra:
        raise InputError(where, unknown_fields(extra, ROW_FIELDS))
    expected = {"elevation_deg", "temperature_c", *axes, *(("time",) if timed else ())}
    if set(row) != expected:
        missing, more = sorted(expected - set(row)), sorted(set(row) - expected)
        raise InputError(
            where, f"has other fields than rows[0]: missing {missing}, extra {more}; every row gives the same"
        )
    for name in ("elevation_deg", "temperature_c", *axes):
        unit = {"elevation_deg": "deg", "temperature_c": "C"}.get(name, AXIS_UNITS.get(name))
        columns[name][k] = _number(row[name], f"{where}.{name}", unit)
    if timed:
        columns["time"][k] = parse_time(row["time"], f"{where}.time")


def _number(value: Any, where: str, unit: str) -> float:
    """A finite JSON number (:func:`kinematics.noise.number`), refused naming ``where`` and the unit."""
    try:
        out = number(value, where)
    except InputError:
        raise InputError(where, f"expected a number ({unit}), got {value!r}") from None
    if not math.isfinite(out):
        raise InputError(where, f"expected a finite number ({unit}), got {value!r}")
    return out


def parse_time(value: Any, where: str) -> float:
    """Seconds from ``value``: a number (seconds, as given) or an ISO 8601 string with a zone (since the epoch).

    Raises:
        InputError: naming ``where``.
    """
    if isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise InputError(where, f"expected seconds or an ISO 8601 time, got {value!r}")
        return float(value)
    if isinstance(value, str):
        try:
            moment = datetime.fromisoformat(value.strip().replace("Z", "+00:00"))
        except ValueError:
            raise InputError(
                where, f"expected seconds or an ISO 8601 time such as 2026-11-02T21:14:00Z, got {value!r}"
            ) from None
        if moment.tzinfo is None:
            raise InputError(where, f"{value!r} has no time zone: add Z (UTC) or +hh:mm")
        return moment.timestamp()
    raise InputError(where, f"expected seconds or an ISO 8601 time, got {value!r}")


def _check_ranges(columns: dict[str, np.ndarray]) -> None:
    """Values outside what a telescope logs: the first such row named, with the unit expected."""
    for name, (low, high), unit in (
        ("elevation_deg", ELEVATION_RANGE_DEG, "deg"),
        ("temperature_c", TEMPERATURE_RANGE_C, "C (a value like 288 is probably Kelvin)"),
    ):
        bad = np.flatnonzero((columns[name] < low) | (columns[name] > high))
        if bad.size:
            raise InputError(
                f"rows[{bad[0]}].{name}", f"{columns[name][bad[0]]:g} is outside [{low:g}, {high:g}] {unit}"
            )
    for axis in AXES:
        if axis in columns:
            limit = AXIS_LIMITS[AXIS_UNITS[axis]]
            bad = np.flatnonzero(np.abs(columns[axis]) > limit)
            if bad.size:
                raise InputError(
                    f"rows[{bad[0]}].{axis}",
                    f"{columns[axis][bad[0]]:g} {AXIS_UNITS[axis]} is beyond {limit:g}: check the unit (mm, deg)",
                )
