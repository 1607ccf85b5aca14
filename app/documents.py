"""Reading and writing the JSON/CSV documents of SPEC sections 2 and 4.

Units at this edge are mm and deg. Every failure raises
:class:`DocumentError` naming the file, the field and the sample index.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from kinematics.errors import InputError
from kinematics.geometry import PRESETS, Geometry
from kinematics.rotations import poses_rad_to_deg
from kinematics.session import Noise, Session

CSV_COLUMNS = ("l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "roll", "pitch", "yaw")


class DocumentError(Exception):
    """A user-facing error about one input document (one line, no traceback)."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field, self.message = source, field, message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")


def read_text(path: str) -> str:
    """Text of ``path``, or of standard input for ``-``."""
    if path == "-":
        return sys.stdin.read()
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise DocumentError(path, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DocumentError(path, "", f"cannot read: {exc}") from None


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not a number JSON allows")


def parse_json(text: str, source: str) -> Any:
    """Parse JSON strictly (NaN and Infinity literals are rejected)."""
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise DocumentError(source, "", f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except ValueError as exc:
        raise DocumentError(source, "", f"invalid JSON: {exc}") from None


def read_json(path: str) -> Any:
    """Parsed JSON document at ``path`` (``-`` = stdin)."""
    return parse_json(read_text(path), path)


def write_json(doc: Any, path: str | None) -> None:
    """Write ``doc`` as JSON to ``path`` (``-`` or None = stdout)."""
    text = json.dumps(doc, indent=1, allow_nan=False, default=_json_default) + "\n"
    if path in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(path).write_text(text)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def sanitize(value: Any) -> Any:
    """Replace non-finite floats by None so that a document stays valid JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: sanitize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [sanitize(v) for v in value]
    return value


def wrap(source: str, fn, *args, **kwargs):
    """Call ``fn`` and turn an InputError into a DocumentError for ``source``."""
    try:
        return fn(*args, **kwargs)
    except InputError as exc:
        raise DocumentError(source, exc.field, exc.message) from None


def load_model(spec: str) -> Geometry:
    """Geometry from a preset name, a Geometry file, a Result file (its ``model``) or a truth file."""
    if spec in PRESETS and not Path(spec).exists():
        return PRESETS[spec].geometry
    doc = read_json(spec)
    if isinstance(doc, dict) and "model" in doc:
        return wrap(spec, Geometry.from_dict, doc["model"], "model")
    if isinstance(doc, dict) and "geometry" in doc and "samples" not in doc:  # a truth file
        return wrap(spec, Geometry.from_dict, doc["geometry"], "geometry")
    return wrap(spec, Geometry.from_dict, doc, "")


QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")


def parse_column_map(text: str | None, source: str = "columns") -> dict[str, str]:
    """``"l1=Leg 1,x=X [mm],..."`` -> {"l1": "Leg 1", "x": "X [mm]"}: our column names to the file's."""
    if not text:
        return {}
    known = set(CSV_COLUMNS) | set(QUATERNION_COLUMNS)
    mapping = {}
    for part in text.split(","):
        ours, sep, theirs = part.partition("=")
        ours, theirs = ours.strip(), theirs.strip()
        if not sep or not theirs or ours not in known:
            raise DocumentError(source, "", f"expected name=column pairs with names from {sorted(known)}, got {part!r}")
        mapping[ours] = theirs
    return mapping


def parse_csv_session(
    text: str, source: str, geometry: Geometry, noise: Noise, columns: dict[str, str] | None = None
) -> Session:
    """Session from CSV (mm, deg).

    The header names the columns ``l1..l6,x,y,z`` and either ``roll,pitch,yaw``
    (deg) or a unit quaternion ``qx,qy,qz,qw``. ``columns`` maps these names to
    the file's own headers (a tracker export's ``Leg 1``, ``X [mm]``, ...);
    other columns of the file (timestamps, comments) are then ignored.
    """
    columns = columns or {}
    reader = csv.reader(io.StringIO(text.strip()))
    rows = list(reader)
    if not rows:
        raise DocumentError(source, "", "empty CSV")
    header = [h.strip() for h in rows[0]]
    name_of = {ours: columns.get(ours, ours) for ours in (*CSV_COLUMNS, *QUATERNION_COLUMNS)}
    euler = all(name_of[c] in header for c in ("roll", "pitch", "yaw"))
    wanted = [*CSV_COLUMNS[:9], *(CSV_COLUMNS[9:] if euler else QUATERNION_COLUMNS)]
    missing = [name_of[c] for c in wanted if name_of[c] not in header]
    extra = [h for h in header if h not in {name_of[c] for c in wanted}]
    if missing or (extra and not columns):
        raise DocumentError(
            source,
            "header",
            f"expected columns {','.join(CSV_COLUMNS)} (or qx,qy,qz,qw for the angles, or a column map); "
            f"missing {missing}, unknown {extra}",
        )
    index = [header.index(name_of[c]) for c in wanted]
    samples = []
    for k, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise DocumentError(source, f"samples[{k}]", f"row {k + 2} has {len(row)} fields, expected {len(header)}")
        try:
            values = [float(row[i]) for i in index]
        except ValueError:
            raise DocumentError(source, f"samples[{k}]", f"row {k + 2} has a field that is not a number") from None
        if euler:
            pose: Any = values[6:]
        else:
            pose = {"position": values[6:9], "quaternion": dict(zip("xyzw", values[9:], strict=True))}
        samples.append({"leg_lengths": values[:6], "pose": pose})
    doc = {"geometry": geometry.to_dict(), "noise": noise.to_dict(), "samples": samples}
    return wrap(source, Session.from_dict, doc)


def load_session(
    path: str, geometry: Geometry | None = None, noise: Noise | None = None, columns: dict[str, str] | None = None
) -> Session:
    """Session from a JSON or CSV file (CSV needs ``geometry`` and ``noise``; ``columns`` maps its headers)."""
    if path.endswith(".csv"):
        if geometry is None or noise is None:
            raise DocumentError(
                path, "", "a CSV session needs --geometry and --position-sigma-mm/--orientation-sigma-deg"
            )
        return parse_csv_session(read_text(path), path, geometry, noise, columns)
    return wrap(path, Session.from_dict, read_json(path))


def poses_from_doc(doc: Any, source: str, key: str = "poses") -> np.ndarray:
    """(N, 6) array from ``{key: [[6] ...]}`` (values as given: mm and deg, or mm)."""
    if not isinstance(doc, dict) or key not in doc:
        raise DocumentError(source, key, f'expected an object {{"{key}": [[6 numbers], ...]}}')
    rows = doc[key]
    if not isinstance(rows, list) or not rows:
        raise DocumentError(source, key, "expected a non-empty list of 6-number rows")
    out = np.empty((len(rows), 6))
    for k, row in enumerate(rows):
        if (
            not isinstance(row, list)
            or len(row) != 6
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
        ):
            raise DocumentError(source, f"{key}[{k}]", "expected 6 numbers")
        out[k] = row
        if not np.all(np.isfinite(out[k])):
            raise DocumentError(source, f"{key}[{k}]", "values must be finite")
    return out


def design_document(d) -> dict[str, Any]:
    """The design output: ``{"poses": [[x, y, z, roll, pitch, yaw]]}`` (mm, deg) plus figures."""
    return {
        "poses": poses_rad_to_deg(d.poses).tolist(),
        "criterion": d.criterion,
        "log_det_information": d.log_det,
        "predicted_rms_position_error_mm": d.predicted_rms_mm,
        "candidates": d.n_candidates,
        "exchanges": d.exchanges,
    }
