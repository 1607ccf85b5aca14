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


def parse_csv_session(text: str, source: str, geometry: Geometry, noise: Noise) -> Session:
    """Session from CSV with header ``l1..l6,x,y,z,roll,pitch,yaw`` (mm, deg)."""
    reader = csv.reader(io.StringIO(text.strip()))
    rows = list(reader)
    if not rows:
        raise DocumentError(source, "", "empty CSV")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in header]
    extra = [c for c in header if c not in CSV_COLUMNS]
    if missing or extra:
        raise DocumentError(
            source, "header", f"expected columns {','.join(CSV_COLUMNS)}; missing {missing}, unknown {extra}"
        )
    index = [header.index(c) for c in CSV_COLUMNS]
    samples = []
    for k, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise DocumentError(source, f"samples[{k}]", f"row {k + 2} has {len(row)} fields, expected {len(header)}")
        try:
            values = [float(row[i]) for i in index]
        except ValueError:
            raise DocumentError(source, f"samples[{k}]", f"row {k + 2} has a field that is not a number") from None
        samples.append({"leg_lengths": values[:6], "pose": values[6:]})
    doc = {"geometry": geometry.to_dict(), "noise": noise.to_dict(), "samples": samples}
    return wrap(source, Session.from_dict, doc)


def load_session(path: str, geometry: Geometry | None = None, noise: Noise | None = None) -> Session:
    """Session from a JSON or CSV file (CSV needs ``geometry`` and ``noise``)."""
    if path.endswith(".csv"):
        if geometry is None or noise is None:
            raise DocumentError(
                path, "", "a CSV session needs --geometry and --position-sigma-mm/--orientation-sigma-deg"
            )
        return parse_csv_session(read_text(path), path, geometry, noise)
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
