"""The document formats shared by the CLI and the REST service (docs/formats.md).

JSON is parsed strictly (no NaN or Infinity literals, bounded nesting), CSV
sessions are read with their header or a column map, and every failure raises
:class:`kinematics.errors.InputError` naming the field and the sample index;
the CLI adds the file name, the REST service turns it into a problem document.
Units at this edge are mm and deg.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from typing import Any

import numpy as np

from kinematics.errors import InputError
from kinematics.geometry import Geometry
from kinematics.rotations import poses_rad_to_deg
from kinematics.session import Noise, Session

CSV_COLUMNS = ("l1", "l2", "l3", "l4", "l5", "l6", "x", "y", "z", "roll", "pitch", "yaw")
QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")
CONDITION_COLUMNS = ("elevation_deg", "temperature_c")  # optional, per sample


WINDOWS_1252_NOTE = (
    "the file is not UTF-8: read as Windows-1252 (Excel's 'CSV'); save it as 'CSV UTF-8' to be sure of the characters"
)


def decode_text(data: bytes) -> tuple[str, str | None]:
    """(text, note): UTF-8 (a byte-order mark accepted), else Windows-1252 with a note saying so."""
    try:
        return data.decode("utf-8-sig"), None
    except UnicodeDecodeError:
        return data.decode("cp1252", errors="replace"), WINDOWS_1252_NOTE


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not a number JSON allows")


def parse_json(text: str, field: str = "") -> Any:
    """Parse JSON strictly: NaN and Infinity literals, absurd nesting and huge integers are refused."""
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(field, f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise InputError(field, "invalid JSON: nested too deeply") from None
    except ValueError as exc:
        raise InputError(field, f"invalid JSON: {exc}") from None


SURROGATE_ESCAPE = r"\\u[dD][89a-fA-F][0-9a-fA-F]{2}"  # a JSON escape of a surrogate, paired or lone
_SURROGATE_ESCAPE = re.compile(SURROGATE_ESCAPE.encode())


def unencodable_path(value: Any) -> str | None:
    """The JSON path of the first string (key or value) that is not valid Unicode text (a lone surrogate,
    which UTF-8 cannot encode: stored, it would break every page that shows it), or None. Iterative, so a
    deep document cannot exhaust the stack."""
    stack: list[tuple[Any, str]] = [(value, "")]
    while stack:
        item, path = stack.pop()
        if isinstance(item, str):
            if not _encodable(item):
                return path or "(body)"
        elif isinstance(item, dict):
            for key, sub in reversed(item.items()):
                name = f"{path}.{key}" if path else str(key)
                if not _encodable(str(key)):
                    return path or "(body)"
                stack.append((sub, name))
        elif isinstance(item, list):
            stack.extend((sub, f"{path}[{k}]") for k, sub in reversed(list(enumerate(item))))
    return None


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def json_body_unencodable(body: bytes) -> str | None:
    """:func:`unencodable_path` of a raw JSON body, parsed only when it carries a surrogate escape at all."""
    if not _SURROGATE_ESCAPE.search(body):
        return None
    try:
        document = json.loads(body)
    except (ValueError, RecursionError):
        return None  # not JSON: the route's own parser says so
    return unencodable_path(document)


def _text(value: str) -> str:
    """``value`` with lone surrogates replaced by U+FFFD (pairs joined): text UTF-8 can encode."""
    return value.encode("utf-16", "surrogatepass").decode("utf-16", "replace")


class JSONText(str):
    """A document serialised already (in a pool or solver process): a JSON column stores it as it is
    (:func:`dump_stored_json`), so that the API process never runs one long json call that holds the GIL."""


def dump_stored_json(value: Any) -> str:
    """A JSON column's text: :class:`JSONText` as it is, anything else through :func:`json.dumps`."""
    return str.__str__(value) if isinstance(value, JSONText) else json.dumps(value)


def load_stored_json(text: str | bytes) -> Any:
    """A stored JSON column, parsed; strings that are not valid Unicode (a lone surrogate an older version
    stored) are repaired, so that no page or answer that shows them can fail. Uploads refuse them now."""
    if isinstance(text, bytes | bytearray | memoryview):
        text = bytes(text).decode("utf-8")  # psycopg hands JSON columns over as bytes
    document = json.loads(text)
    if not re.search(SURROGATE_ESCAPE, text):
        return document
    stack = [document]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            for key in list(item):
                value = item.pop(key)
                item[_text(key)] = _text(value) if isinstance(value, str) else value
                stack.append(item[_text(key)])
        elif isinstance(item, list):
            for k, value in enumerate(item):
                if isinstance(value, str):
                    item[k] = _text(value)
                stack.append(value)
    return _text(document) if isinstance(document, str) else document


def sanitize(value: Any) -> Any:
    """Replace non-finite floats (and numpy scalars/arrays) so that a document stays valid JSON (NaN -> null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: sanitize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [sanitize(v) for v in value]
    if isinstance(value, np.ndarray):
        return sanitize(value.tolist())
    if isinstance(value, np.generic):
        return sanitize(value.item())
    return value


def parse_column_map(text: str | None, field: str = "columns", names=None) -> dict[str, str]:
    """``"l1=Leg 1,x=X [mm],..."`` -> {"l1": "Leg 1", "x": "X [mm]"}: our column names (``names``, default a
    session's) to the file's."""
    if not text:
        return {}
    known = set(names) if names is not None else set(CSV_COLUMNS) | set(QUATERNION_COLUMNS) | set(CONDITION_COLUMNS)
    mapping = {}
    for part in text.split(","):
        ours, sep, theirs = part.partition("=")
        ours, theirs = ours.strip(), theirs.strip()
        if not sep or not theirs or ours not in known:
            raise InputError(field, f"expected name=column pairs with names from {sorted(known)}, got {part!r}")
        mapping[ours] = theirs
    return mapping


DELIMITERS = ",;\t"
SNIFF_LINES = 5


def csv_delimiter(text: str) -> str:
    """The delimiter of a CSV text: comma, semicolon (European exports, with decimal commas) or tab.

    ``csv.Sniffer`` on the first lines (the header and a few rows: a comma inside one header such as
    ``Y, mm`` does not outvote the semicolons every row has); a text it cannot read (a single column)
    falls back to the header's most frequent candidate, comma on a tie.
    """
    sample = "\n".join(text.split("\n", SNIFF_LINES)[:SNIFF_LINES])
    try:
        return csv.Sniffer().sniff(sample, delimiters=DELIMITERS).delimiter
    except csv.Error:
        first = sample.split("\n", 1)[0]
        return max(DELIMITERS, key=lambda d: (first.count(d), d == ","))


def parse_csv_session(
    text: str,
    geometry: Geometry,
    noise: Noise,
    columns: dict[str, str] | None = None,
    field: str = "",
    notes: list[str] | None = None,
) -> Session:
    """Session from CSV (mm, deg).

    The header names the columns ``l1..l6,x,y,z`` and either ``roll,pitch,yaw``
    (deg) or a unit quaternion ``qx,qy,qz,qw``, and optionally the sample's
    conditions ``elevation_deg,temperature_c`` (both). ``columns`` maps these names to
    the file's own headers (a tracker export's ``Leg 1``, ``X [mm]``, ...).
    Other columns of the file (timestamps, comments) are ignored, and ``notes`` (when given) gets one
    sentence naming them; a missing column is refused, naming the file's columns it may have meant.
    """
    columns = columns or {}
    text = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").strip()  # BOM; CR-only exports
    delimiter = csv_delimiter(text)
    try:
        rows = list(csv.reader(io.StringIO(text), delimiter=delimiter))
    except csv.Error as exc:
        raise InputError(field or "body", f"unreadable CSV: {exc}") from None
    if not rows:
        raise InputError(field or "body", "empty CSV")
    header = _header(rows[0], columns)
    name_of = {ours: columns.get(ours, ours) for ours in (*CSV_COLUMNS, *QUATERNION_COLUMNS, *CONDITION_COLUMNS)}
    quaternion = all(name_of[c] in header for c in QUATERNION_COLUMNS)
    euler = not quaternion or any(name_of[c] in header for c in ("roll", "pitch", "yaw"))
    wanted = [*CSV_COLUMNS[:9], *(CSV_COLUMNS[9:] if euler else QUATERNION_COLUMNS)]
    with_conditions = any(name_of[c] in header for c in CONDITION_COLUMNS)
    if with_conditions:
        wanted += list(CONDITION_COLUMNS)
    missing = [name_of[c] for c in wanted if name_of[c] not in header]
    extra = [h for h in header if h not in {name_of[c] for c in wanted}]
    if extra and not missing and notes is not None:
        notes.append(f"columns {extra} are not session columns: ignored")
    if missing:
        raise InputError(
            "header",
            f"expected columns {','.join(CSV_COLUMNS)} (or qx,qy,qz,qw for the angles); missing {missing}, "
            f"unknown [{', '.join(_did_you_mean(h) for h in extra)}]. Map the file's own headers with a column map: "
            '--csv-columns "l1=Leg 1,...,x=X,..." (CLI) or the columns query parameter (REST)',
        )
    index = [header.index(name_of[c]) for c in wanted]
    if delimiter == ";":  # decimal commas go with semicolons
        rows = [rows[0]] + [[v.replace(",", ".") for v in row] for row in rows[1:]]
    samples = []
    for k, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise InputError(f"samples[{k}]", f"row {k + 2} has {len(row)} fields, expected {len(header)}")
        try:
            values = [float(row[i]) for i in index]
        except ValueError:
            raise InputError(f"samples[{k}]", f"row {k + 2} has a field that is not a number") from None
        samples.append(_sample(values, euler, with_conditions))
    return Session.from_dict({"geometry": geometry.to_dict(), "noise": noise.to_dict(), "samples": samples})


def _sample(values: list[float], euler: bool, with_conditions: bool) -> dict[str, Any]:
    """A Session sample from one CSV row's values in column order (legs, pose as angles or a quaternion,
    then the conditions when given)."""
    conditions = values[-2:] if with_conditions else None
    values = values[:-2] if with_conditions else values
    if euler:
        pose: Any = values[6:]
    else:
        pose = {"position": values[6:9], "quaternion": dict(zip("xyzw", values[9:], strict=True))}
    sample = {"leg_lengths": values[:6], "pose": pose}
    if conditions is not None:
        sample["conditions"] = dict(zip(CONDITION_COLUMNS, conditions, strict=True))
    return sample


def _did_you_mean(name: str) -> str:
    import difflib

    match = difflib.get_close_matches(name.lower(), [*CSV_COLUMNS, *QUATERNION_COLUMNS, *CONDITION_COLUMNS], 1)
    return f"{name!r} (did you mean {match[0]!r}?)" if match else repr(name)


def _canonical(name: str) -> str:
    """A header as spreadsheets and instruments write it, in our terms: ``Leg 1 [mm]`` -> ``l1``, ``X (mm)`` -> ``x``,
    ``Roll [deg]`` -> ``roll`` (units in brackets dropped, case, spaces and separators ignored)."""
    import re

    bare = re.sub(r"\s*[\[(][^\])]*[\])]\s*$", "", name).strip().lower()
    bare = re.sub(r"[\s_\-./]+", "", bare)
    leg = re.fullmatch(r"(?:leg|l|length|leglength)([1-6])(?:mm)?", bare)
    if leg:
        return f"l{leg.group(1)}"
    aliases = {
        "elevation": "elevation_deg",
        "elevationdeg": "elevation_deg",
        "temperature": "temperature_c",
        "temperaturec": "temperature_c",
    }
    return aliases.get(bare, bare)


def _header(raw: list[str], columns: dict[str, str]) -> list[str]:
    """The header, our own column names matched loosely (:func:`_canonical`); duplicates refused."""
    header = [h.strip() for h in raw]
    mapped = set(columns.values())
    known = {c.lower(): c for c in (*CSV_COLUMNS, *QUATERNION_COLUMNS, *CONDITION_COLUMNS)}
    out = [h if h in mapped else known.get(_canonical(h), h) for h in header]
    seen = set()
    for h in out:
        if h in seen:
            raise InputError("header", f"column {h!r} appears twice")
        seen.add(h)
    return out


def rows_from_doc(doc: Any, key: str = "poses") -> np.ndarray:
    """(N, 6) array from ``{key: [[6] ...]}`` (values as given: mm and deg, or mm)."""
    if not isinstance(doc, dict) or key not in doc:
        raise InputError(key, f'expected an object {{"{key}": [[6 numbers], ...]}}')
    rows = doc[key]
    if not isinstance(rows, list) or not rows:
        raise InputError(key, "expected a non-empty list of 6-number rows")
    out = np.empty((len(rows), 6))
    for k, row in enumerate(rows):
        if (
            not isinstance(row, list)
            or len(row) != 6
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
        ):
            raise InputError(f"{key}[{k}]", "expected 6 numbers")
        try:
            out[k] = row
        except OverflowError:
            raise InputError(f"{key}[{k}]", "a value is too large for a number") from None
        if not np.all(np.isfinite(out[k])):
            raise InputError(f"{key}[{k}]", "values must be finite")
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
        **({"term_sigmas": d.term_sigmas} if d.term_sigmas else {}),
    }


def pose_from_text(text: str, field: str) -> list[float]:
    """``"x,y,z,roll,pitch,yaw"`` (mm, deg) -> 6 finite numbers; InputError naming ``field`` otherwise."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not all(np.isfinite(values)):
        raise InputError(field, "expected x,y,z,roll,pitch,yaw: 6 finite numbers in mm and deg")
    return values
