"""Answers that carry a stored document as the text stored, never parsed and serialised again in this process.

One C ``json.loads``/``json.dumps`` of a 100,000-sample session (26 MB) or its Result (~60 MB) holds the GIL for
most of a second or more, and with it every request of the process (``/health`` included). The answer's own fields
are serialised by pydantic; the document's text is spliced in under its key.
"""

from __future__ import annotations

import json
import re

from fastapi import Response
from pydantic import BaseModel

from app.core.formats import SURROGATE_ESCAPE, load_stored_json

_SURROGATE = re.compile(SURROGATE_ESCAPE)


def with_stored_text(head: BaseModel, key: str, text: str | None) -> Response:
    """``head`` as JSON with ``key`` set to the stored JSON ``text`` (null when None); a text an older version
    stored with a lone surrogate escape is repaired first (:func:`app.core.formats.load_stored_json`)."""
    if text is not None and _SURROGATE.search(text):
        text = json.dumps(load_stored_json(text))
    fields = head.model_dump_json(exclude={key})
    return Response(f'{fields[:-1]},"{key}":{"null" if text is None else text}}}', media_type="application/json")
