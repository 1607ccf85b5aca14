"""File handling of the CLI: reading and writing the documents of docs/formats.md.

Every failure raises :class:`DocumentError` naming the file, the field and the
sample index, which the CLI prints as one line (exit code 2). ``-`` is standard
input or output.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import orjson

from app.cli.errors import DocumentError
from app.core.formats import parse_csv_session, parse_json
from factors.result.document import CalibrationResult
from kinematics.errors import InputError
from kinematics.geometry import PRESETS, Geometry
from kinematics.session import Noise, Session

T = TypeVar("T")


def note(message: str) -> None:
    """One line of information on stderr."""
    print(f"subcal: {message}", file=sys.stderr)


def progress(message: str) -> None:
    """A line saying what takes a while, on stderr when it is a terminal (never in logs or pipes)."""
    if sys.stderr.isatty():
        note(message)


def wrap(source: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """Call ``fn`` and turn an InputError into a DocumentError for ``source``."""
    try:
        return fn(*args, **kwargs)
    except InputError as exc:
        raise DocumentError(source, exc.field, exc.message) from None


def read_text(path: str) -> str:
    """Text of ``path``, or of standard input for ``-``."""
    if path == "-":
        return sys.stdin.read()
    from app.core.formats import decode_text

    try:
        text, decoded = decode_text(Path(path).read_bytes())
    except FileNotFoundError:
        raise DocumentError(path, "", "file not found") from None
    except OSError as exc:
        raise DocumentError(path, "", f"cannot read: {exc}") from None
    if decoded:
        note(f"{path}: {decoded}")
    return text


def read_json(path: str) -> Any:
    """Parsed JSON document at ``path`` (``-`` = stdin)."""
    return wrap(path, parse_json, read_text(path))


def write_json(doc: Any, path: str | None) -> None:
    """Write ``doc`` as indented JSON to ``path`` (``-`` or None = stdout); non-finite numbers become null."""
    data = orjson.dumps(doc, option=orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_APPEND_NEWLINE)
    if path in (None, "-"):
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
    else:
        Path(path).write_bytes(data)


def write_text(text: str, path: str | None) -> None:
    """Write text to ``path`` (``-`` or None = stdout)."""
    if path in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(path).write_text(text)


def load_model(spec: str) -> Geometry:
    """Geometry from a preset name, a Geometry file, a Result file (its ``model``) or a truth file."""
    if spec in PRESETS and not Path(spec).exists():
        return PRESETS[spec].geometry
    return _model_of(spec, read_json(spec))


def _model_of(spec: str, doc: Any) -> Geometry:
    """The Geometry a model file's document holds (see :func:`load_model`)."""
    if isinstance(doc, dict) and "model" in doc:
        return wrap(spec, Geometry.from_dict, doc["model"], "model")
    if isinstance(doc, dict) and "geometry" in doc and "samples" not in doc:  # a truth file
        return wrap(spec, Geometry.from_dict, doc["geometry"], "geometry")
    return wrap(spec, Geometry.from_dict, doc, "")


def load_model_and_terms(spec: str, approach: str = "sequence"):
    """(Geometry, condition terms or None, leg terms or None) of a model spec (:func:`load_model`); the terms
    and the leg terms (:class:`kinematics.leg_terms.LegCorrection`, commanded under ``approach``) come from a
    Result."""
    from kinematics.conditions import ConditionTerms
    from kinematics.leg_terms import LegCorrection

    if spec in PRESETS and not Path(spec).exists():
        return PRESETS[spec].geometry, None, None
    doc = read_json(spec)
    model = _model_of(spec, doc)
    result = isinstance(doc, dict) and "parameters" in doc
    legs = wrap(spec, LegCorrection.from_result_block, doc.get("leg_terms"), approach) if result else None
    block = doc.get("conditions") if result else None
    if block is None:
        return model, None, legs
    return model, wrap(spec, ConditionTerms.from_dict, block.get("estimates"), "conditions.estimates"), legs


def load_simulated_machine(spec: str):
    """(Geometry or None, actuator errors) of ``campaign run --simulate``: ``random`` (None: drawn from the seed),
    a preset, a Geometry or Result file, or a truth file whose ``actuator_errors`` name the actuators' errors
    (docs/live-campaign.md, "Simulated machines"; without a ``geometry`` the machine is drawn from the seed)."""
    from kinematics.simulate_leg_errors import parse_actuator_errors

    if spec == "random" or (spec in PRESETS and not Path(spec).exists()):
        return (None if spec == "random" else PRESETS[spec].geometry), ()
    doc = read_json(spec)
    errors = wrap(spec, parse_actuator_errors, doc.get("actuator_errors") if isinstance(doc, dict) else None)
    if isinstance(doc, dict) and errors and not {"geometry", "model"} & set(doc):
        return None, errors
    return _model_of(spec, doc), errors


def load_truth(path: str | None):
    """(Geometry, condition terms or None) of a ``--truth`` file; (None, None) without one."""
    from kinematics.conditions import ConditionTerms

    if not path:
        return None, None
    doc = read_json(path)
    terms = doc.get("condition_terms") if isinstance(doc, dict) else None
    terms = None if terms is None else wrap(path, ConditionTerms.from_dict, terms, "condition_terms")
    return _model_of(path, doc), terms


def load_result(path: str) -> CalibrationResult:
    """A calibration Result file."""
    return wrap(path, CalibrationResult.from_dict, read_json(path))


def load_session(
    path: str, geometry: Geometry | None = None, noise: Noise | None = None, columns: dict[str, str] | None = None
) -> Session:
    """Session from a JSON or CSV file (CSV needs ``geometry`` and ``noise``; ``columns`` maps its headers).

    ``geometry`` also fills in a JSON session without one.
    """
    if path.endswith(".csv"):
        needed = [
            option
            for option, value in (("--geometry", geometry), ("--position-sigma-mm/--orientation-sigma-deg", noise))
            if value is None
        ]
        if needed:
            raise DocumentError(path, "", f"a CSV session needs {' and '.join(needed)} (a CSV file carries neither)")
        notes: list[str] = []
        session = wrap(path, parse_csv_session, read_text(path), geometry, noise, columns, notes=notes)
        for text in notes:
            note(f"{path}: {text}")
        return session
    text = read_text(path)
    if not text.strip():  # the words of the service for the same mistake
        raise DocumentError(path, "body", "is empty: expected a Session JSON object or CSV")
    return wrap(path, Session.from_dict, wrap(path, parse_json, text), geometry)
