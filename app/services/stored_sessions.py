"""Session documents made ready to store, without one long JSON call in the API process.

One C ``json.loads`` or ``json.dumps`` of a 100,000-sample session (26 MB) holds the GIL for 0.7-0.9 s, and with it
every other request of the process (``/health`` waited up to 1.3 s: BENCHMARKS.md "production"). So an upload's
parse, input checks, summary, digest and serialisation are one function (:func:`prepare_upload`), run in a pool
process when the body is large (:func:`app.jobs.interactive.by_size`); the API process stores the text as it is
(:class:`app.core.formats.JSONText`) and reads it back as text (:func:`app.db.crud.session_text`) for answers and
solver processes, which parse it themselves.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from app.core.formats import JSONText, parse_column_map, parse_csv_session, parse_json, sanitize
from app.db.crud import samples_digest
from app.services import use_cases
from app.services.summary import session_summary
from kinematics.errors import InputError
from kinematics.geometry import Geometry, same_geometry
from kinematics.session import Noise, Session


@dataclass(frozen=True, kw_only=True)
class PreparedSession:
    """A parsed, checked session ready to store.

    Attributes:
        text: the Session document (mm, deg) as JSON text.
        n_samples: its number of samples.
        summary: :func:`app.services.summary.session_summary` of it.
        digest: :func:`app.db.crud.samples_digest` of it (the same samples are stored once per actuator).
        warnings: the input checks' warnings.
    """

    text: JSONText
    n_samples: int
    summary: dict[str, Any]
    digest: str
    warnings: list[str] = field(default_factory=list)


def prepared(session: Session, warnings: list[str] | None = None) -> PreparedSession:
    """A parsed Session made ready to store (its document built, summarised, digested and serialised)."""
    document = sanitize(session.to_dict())
    text = JSONText(json.dumps(document))
    return PreparedSession(
        text=text,
        n_samples=session.n_samples,
        summary=session_summary(document),
        digest=samples_digest(document),
        warnings=warnings or [],
    )


def parse_session_json(text: str, default_geometry: Geometry, max_samples: int) -> Session:
    """A Session from a JSON body, validated by the one Session validator the CLI uses too
    (:meth:`kinematics.session.Session.from_dict`: the field, the sample index, the unit, "did you mean");
    :class:`SessionCreate` stays the OpenAPI schema of the body."""
    return Session.from_dict(parse_json(text), default_geometry=default_geometry, max_samples=max_samples)


def parse_session_csv(
    text: str, geometry: Geometry, noise: Noise, columns: str | None, max_samples: int, notes: list[str]
) -> Session:
    """A Session from a CSV body (noise from the query parameters); ``notes`` gets what was ignored."""
    session = parse_csv_session(text, geometry, noise, parse_column_map(columns, "columns"), notes=notes)
    if session.n_samples > max_samples:
        raise InputError("samples", f"{session.n_samples} samples exceed the limit of {max_samples}")
    return session


def check_upload(session: Session, geometry: Geometry) -> list[str]:
    """The calibration's input checks on an upload (refused before anything is stored); the warnings."""
    if not same_geometry(session.geometry, geometry):
        raise InputError(
            "geometry",
            "differs from the actuator's nominal geometry: a changed actuator is a new actuator (register it "
            "under a new name, e.g. with a revision suffix), so that its calibrations and drift stay comparable; "
            "or leave geometry out to use the actuator's",
        )
    return use_cases.check_session(session)


def prepare_upload(
    text: str, geometry: dict[str, Any], max_samples: int, csv: dict[str, Any] | None = None
) -> PreparedSession:
    """An uploaded body (Session JSON, or CSV when ``csv`` gives ``noise`` (1 sigma, mm and deg) and ``columns``)
    parsed, checked against the actuator's ``geometry`` document and made ready to store.

    Raises:
        InputError: naming the field and sample, the unit expected; nothing is stored then.
    """
    nominal = Geometry.from_dict(geometry, "actuator.geometry")
    if csv is None:
        session, notes = parse_session_json(text, nominal, max_samples), []
    else:
        notes: list[str] = []
        noise = Noise.from_dict(csv["noise"])
        session = parse_session_csv(text, nominal, noise, csv.get("columns"), max_samples, notes)
    return prepared(session, [*notes, *check_upload(session, nominal)])
