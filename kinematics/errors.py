"""The one error type for bad user input, shared by library, CLI and service.

It carries the JSON path of the offending field (``samples[3].pose``) so that the
CLI can print one line and the REST service can fill a problem document.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError


class InputError(ValueError):
    """Bad input: names the field (JSON path), says what was expected and the unit.

    Attributes:
        field: JSON-path-like location, e.g. ``"samples[3].leg_lengths"``.
        message: what is wrong and what was expected.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)

    def __reduce__(self):
        # picklable across processes (worker pools re-raise it in the caller)
        return (type(self), (self.field, self.message))


def unknown_fields(extra, allowed) -> str:
    """The message for unknown fields: each with the allowed name it is closest to ("did you mean"), then all
    allowed names; the same wording from every validator and front end."""
    import difflib

    allowed = sorted(map(str, allowed))
    hints = []
    for name in sorted(map(str, extra)):
        close = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
        if close:
            hints.append(f"{name!r}: did you mean {close[0]!r}?")
    hint = f" ({'; '.join(hints)})" if hints else ""
    return f"unknown fields {sorted(map(str, extra))}{hint}; allowed {allowed}"


def validation_message(error: dict) -> str:
    """One pydantic error's message (a dict of ``ValidationError.errors()``) with the value sent when it is a short
    scalar (``Input should be greater than or equal to 1, got 0``): the wording of every validator built on
    pydantic, so that the CLI and the REST service say the same."""
    message = str(error.get("msg", "invalid value"))
    if error.get("type") == "value_error":  # a validator's own sentence (it says the value), without "Value error, "
        return message.removeprefix("Value error, ")
    value = error.get("input")
    if isinstance(value, bool | int | float | str) and len(repr(value)) <= SHOWN_VALUE_CHARS:
        message += f", got {value!r}"
    return message


SHOWN_VALUE_CHARS = 40  # a longer value sent is not repeated in the message


def input_error(exc, prefix: str, allowed: list[str] | None = None) -> InputError:
    """The first error of a pydantic ``ValidationError`` ``exc`` as an InputError with a JSON path under ``prefix``
    (``options.tukey_c``).

    Unknown fields are listed together with the ``allowed`` ones, as the other documents do.
    """
    errors = exc.errors()
    extra = [e["loc"][0] for e in errors if e.get("type") == "extra_forbidden" and len(e.get("loc", ())) == 1]
    if extra and allowed is not None:
        return InputError(prefix, unknown_fields(extra, allowed))
    first = errors[0] if errors else {"loc": (), "msg": "invalid value"}
    path = prefix
    for part in first.get("loc", ()):
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return InputError(path, f"{validation_message(first)}{more}")


def validated(model, doc: Any, where: str, allowed: list[str] | None = None):
    """``doc`` (a JSON value) validated as the pydantic ``model``: every document's one way in.

    Raises:
        InputError: naming the first invalid field's path under ``where`` (:func:`input_error`; unknown fields
            listed with the ``allowed`` ones).
    """
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        raise input_error(exc, where, allowed) from None
